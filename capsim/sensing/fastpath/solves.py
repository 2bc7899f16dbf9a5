"""The reference solves a fast path is fitted to and checked against: random limb poses solved
in resumable chunks (`generate`), read back as a `PoseSet`, and the fast path's tolerance.

Used by `python -m capsim.fastpath_fit` (fitting) and `python -m capsim.bench` (checking).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capsim import fileio
from capsim.sensing import limb_samples
from capsim.sensing.sensor import Sensor

__all__ = ["PoseSet", "generate", "geometry_sensor", "load_poses", "solve_pose", "tolerance"]

MAX_CAPSULES = 2
CHUNK = 8
TOLERANCE_ABS = 0.002e-12
TOLERANCE_REL = 0.02
PF = 1e12


def tolerance(increase: np.ndarray) -> np.ndarray:
    """The fast path's target per reading: |C_fast - C_ref| <= max(2 fF, 2 % of the reference increase)."""
    return np.maximum(TOLERANCE_ABS, TOLERANCE_REL * np.abs(increase))


def geometry_sensor(geometry: str) -> Sensor:
    """The sensor whose reference geometry a surrogate is fitted to."""
    if geometry not in ("bare", "cloth"):
        raise ValueError(f"unknown geometry {geometry!r}; expected 'bare' or 'cloth'")
    return Sensor(cover="wet_cloth" if geometry == "cloth" else "none")


def solve_pose(geometry: str, capsules: np.ndarray) -> dict[str, np.ndarray]:
    """Reference results of one pose: the network seen from the electrodes and the limb
    (`Network.reduced`: the Maxwell matrix, complex with the wet cloth) and both modes' readings."""
    network = geometry_sensor(geometry).reference_network(capsules)
    return {
        "maxwell": network.reduced(),
        "grounded": network.readings("grounded"),
        "floating": network.readings("floating"),
    }


def chunk_poses(seed: int, chunk: int, ranges: limb_samples.PoseRanges) -> list[tuple[str, np.ndarray]]:
    """The poses of one chunk: a pure function of (seed, chunk)."""
    rng = np.random.default_rng([seed, chunk])
    return [limb_samples.sample_limb(rng, ranges) for _ in range(CHUNK)]


def _solve_chunk(args: tuple[str, int, int, limb_samples.PoseRanges, Path]) -> Path:
    geometry, seed, chunk, ranges, out = args
    path = out / f"chunk_{chunk:05d}.npz"
    if path.exists():
        return path
    poses = chunk_poses(seed, chunk, ranges)
    capsules = np.zeros((CHUNK, MAX_CAPSULES, 7))
    count = np.zeros(CHUNK, dtype=int)
    results = [solve_pose(geometry, c) for _, c in poses]
    for i, (_, c) in enumerate(poses):
        capsules[i, : len(c)] = c
        count[i] = len(c)
    fileio.atomic_savez(
        path,
        capsules=capsules,
        count=count,
        kind=np.array([k for k, _ in poses]),
        **{key: np.stack([r[key] for r in results]) for key in results[0]},
    )
    return path


def generate(out: Path, geometry: str, samples: int, seed: int, ranges: limb_samples.PoseRanges, workers: int) -> None:
    """Solve `samples` random poses into `out` (resumable), with a progress bar."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    free_path = out / "free_space.npz"
    if not free_path.exists():
        fileio.atomic_savez(free_path, **solve_pose(geometry, np.zeros((0, 7))))
    chunks = range(int(np.ceil(samples / CHUNK)))
    todo = [(geometry, seed, c, ranges, out) for c in chunks if not (out / f"chunk_{c:05d}.npz").exists()]
    with tqdm(total=len(chunks), initial=len(chunks) - len(todo), desc=f"reference solves ({geometry})", unit="chunk") as bar:
        if workers <= 1:
            for job in todo:
                _solve_chunk(job)
                bar.update()
        else:
            with ProcessPoolExecutor(workers) as pool:
                for _ in pool.map(_solve_chunk, todo):
                    bar.update()


@dataclass
class PoseSet:
    """Solved poses: limbs (N, M, 7) with their capsule counts, and the reference results."""

    capsules: list[np.ndarray]
    maxwell: np.ndarray
    """Per pose the network seen from the electrodes and the limb (`Network.reduced`)."""
    grounded: np.ndarray
    floating: np.ndarray
    kind: np.ndarray
    free_space: np.ndarray
    """The electrodes' network in free space."""


def _read(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The arrays `keys` of a pose file; ValueError of one line naming it."""
    try:
        return fileio.load_arrays(path, keys)
    except FileNotFoundError:
        raise
    except ValueError as error:
        raise ValueError(f"{path} is not a readable file of solved poses ({error}); delete it, and the same "
                         "command solves it again") from None


def load_poses(folder: Path) -> PoseSet:
    """Read every chunk of a folder written by `generate`; a damaged or foreign file is a ValueError."""
    files = sorted(Path(folder).glob("chunk_*.npz"))
    if not files:
        raise FileNotFoundError(f"no solved poses in {folder}")
    capsules, maxwell, grounded, floating, kind = [], [], [], [], []
    for f in files:
        d = _read(f, ("capsules", "count", "maxwell", "grounded", "floating", "kind"))
        capsules += [c[:n] for c, n in zip(d["capsules"], d["count"])]
        maxwell.append(d["maxwell"])
        grounded.append(d["grounded"])
        floating.append(d["floating"])
        kind.append(d["kind"])
    free = _read(Path(folder) / "free_space.npz", ("maxwell",))["maxwell"]
    return PoseSet(capsules, np.concatenate(maxwell), np.concatenate(grounded), np.concatenate(floating),
                   np.concatenate(kind), free)
