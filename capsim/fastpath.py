"""Fast path of the sensor model: a surrogate of the reference solver plus the exact circuit.

The reference boundary-element solve gives, for a limb pose, the Maxwell matrix of the
conductors (six electrodes, the limb). Its limb-induced change is a smooth function of the
limb geometry near the sensor. The fast path describes that geometry by the limb's signed
distance, direction and radius at fixed probe points around the plate and maps it with an
ensemble of small multilayer perceptrons, fitted to reference solves
(`python -m capsim.fastpath_fit`), to the Maxwell-matrix change; the measurement circuit
(grounded or floating neighbours, pin strays, body-to-earth coupling) is then solved exactly,
batched. The wet cloth is a distributed RC sheet; its nodes carry no external current, so
they are eliminated exactly at the touch-sense frequency (`capsim.circuit.Network.reduced`)
and its surrogate predicts the complex change of that reduced network instead, leaving the
strays and the body's coupling free there too. The cloth's network is not smooth in the pose:
a panel's contact with the skin switches on at a distance, so that surrogate also sees the
cloth's contact pattern, computed by the reference's own rule (`cloth_features`). Weights
ship in capsim/data/ and load with `allow_pickle=False`.

A fitted file records the parameters it was fitted with (`fit_parameters`: the layout, and for
the wet cloth the cloth and the frequency); `capacitance` compares them with those of the
sensor that asks and refuses a mismatch. The shipped files predate that record and keep it in
a sidecar JSON beside them, tied to the file by its sha256 (so the files' bytes, which
datasets record, are unchanged).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from capsim import layout, resources
from capsim.circuit import measure
from capsim.ensemble import Ensemble
from capsim.geometry import capsule_distance, capsule_distance_grid
from capsim.meshing import graded_nodes


ASINH_SCALE = 1e-15
"""Farads; targets are asinh(value / scale): relative above ~1 fF, absolute below."""


def probe_points() -> np.ndarray:
    """Probe points (P, 3), sensor frame: the plate plane, then three layers below it.

    The set is symmetric under x -> -x and y -> -y, so mirrored layouts map probes onto probes.
    """
    layers = [  # (depth, half-extent x, half-extent y, n_x, n_y)
        (0.0, 0.0575, 0.0425, 7, 5),
        (-0.025, 0.08, 0.06, 5, 3),
        (-0.07, 0.12, 0.09, 5, 3),
        (-0.15, 0.20, 0.15, 3, 3),
    ]
    points = []
    for z, hx, hy, nx, ny in layers:
        gx, gy = np.meshgrid(np.linspace(-hx, hx, nx), np.linspace(-hy, hy, ny), indexing="ij")
        points.append(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)]))
    return np.concatenate(points)


def features(capsules: np.ndarray, cloth: Mapping | None = None) -> np.ndarray:
    """Surrogate inputs (..., F): the limb's geometry seen from the probes.

    For every probe: the signed distance to the limb surface, log-scaled (cm); for the probes
    on the plate also the direction to the closest surface point and the radius of the
    capsule it lies on (local orientation and curvature). With `cloth` (a wet cloth's
    `fit_parameters`), also the limb seen from that cloth (`cloth_features`).
    """
    capsules = np.asarray(capsules, dtype=float)
    batch = capsules.shape[:-2]
    flat = capsules.reshape(math.prod(batch), *capsules.shape[-2:])  # (N, M, 7)
    width = len(_PROBES) + 4 * _N_PLATE
    out = np.empty((len(flat), width))
    step = _block(_PROBES, flat)
    for i in range(0, len(flat), step):
        _limb_features(flat[i:i + step], out[i:i + step])
    if cloth is not None:
        out = np.concatenate([out, cloth_features(flat, cloth)], axis=-1)
    return out.reshape(*batch, out.shape[-1])


def _block(points: np.ndarray, capsules: np.ndarray) -> int:
    """Limbs (N, M, 7) per block of their distances to `points` (P, 3): ~2^16 distances (the
    working arrays stay in cache), in multiples of 32 limbs."""
    return 32 * max(1, 2**11 // (len(points) * max(1, capsules.shape[1])))


def _limb_features(capsules: np.ndarray, out: np.ndarray) -> None:
    """`features` of limbs (N, M, 7), less the cloth's, into `out` (N, F)."""
    n = len(capsules)
    surface, t = (a.transpose(2, 1, 0) for a in capsule_distance_grid(_PROBES, capsules))  # (P, M, N)
    sdf = surface.min(axis=1)
    # The capsule nearest to each plate probe gives its direction and radius.
    nearest = surface[:_N_PLATE].argmin(axis=1)  # (plate probes, N)
    limbs = np.arange(n)
    closest = capsules.transpose(2, 1, 0)[:, nearest, limbs]  # (7, plate probes, N)
    along = t[_PLATE_INDEX, nearest, limbs]
    start = closest[:3]
    offset = _PLATE_PROBES_T - start - along * (closest[3:6] - start)  # (3, plate probes, N)
    norm = np.sqrt(np.add.reduce(offset * offset, axis=0))
    direction = offset / np.clip(norm, 1e-12, np.inf)
    # On the plate the limb is never touched (sdf > 0) and the readings follow log(gap);
    # below it a probe may lie inside the limb, so a signed, log-like asinh.
    p, q = len(_PROBES), len(_PROBES) + 3 * _N_PLATE
    out[:, :_N_PLATE] = np.log(np.clip(sdf[:_N_PLATE], 1e-4, np.inf) / 0.01).T
    out[:, _N_PLATE:p] = np.arcsinh(sdf[_N_PLATE:] / 0.01).T
    out[:, p:q] = direction.transpose(2, 1, 0).reshape(n, -1)
    out[:, q:] = np.log(closest[6] / 0.05).T


def cloth_features(capsules: np.ndarray, cloth: Mapping) -> np.ndarray:
    """The wet cloth of `cloth` (its `fit_parameters`) seen from the limbs (N, M, 7): per quad of its mesh, the skin's
    log distance from the cloth's mid-plane (cm, up to CLOTH_RANGE) and the fraction of its
    panels at the skin's potential, touching it or pressed onto it (N, 2 Q).

    The cloth sits under the plate, so near it the network follows the distance to the cloth
    rather than to the plate; and the reference switches a panel's contact on and off at a
    skin distance (`capsim.layout.cloth_contact`), a step that no smooth function of
    distances reproduces: the same rule applied here hands the step to the surrogate.
    """
    thickness = float(cloth["cloth_thickness"])
    mesh = _cloth_mesh(thickness, float(cloth["cloth_sheet_resistance"]), tuple(cloth["cloth_divisions"]))
    quads = len(mesh.centroids) // 2
    # Far from the cloth: the skin held at CLOTH_RANGE, no contact.
    out = np.zeros((len(capsules), 2 * quads))
    out[:, :quads] = np.log(CLOTH_RANGE / 0.01)
    # The distance is 1-Lipschitz: a limb farther than CLOTH_RANGE + reach from every cover
    # point is farther than CLOTH_RANGE from every panel.
    near = np.flatnonzero(_surface_distance(mesh.cover_points, capsules).min(axis=1) <= CLOTH_RANGE + mesh.reach)
    if len(near) == 0:
        return out
    skin_gap = _surface_distance(mesh.centroids[mesh.by_quad], capsules[near])  # (n, panels), quad by quad
    keep, contact = layout.cloth_contact(skin_gap, np.ones(skin_gap.shape[-1]), thickness,
                                         float(cloth["cloth_contact_conductance"]))
    distance = np.log(np.clip(skin_gap, 0.05 * thickness, CLOTH_RANGE) / 0.01)
    states = np.concatenate([distance, (contact > 0) | ~keep], axis=-1)  # (n, 2 panels)
    out[near] = 0.5 * (states[:, 0::2] + states[:, 1::2])
    return out


CLOTH_RANGE = 0.04
"""Metres; farther, the cloth features hold the skin at this distance (the plate's probes see it)."""


def _surface_distance(points: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """Signed distance (N, P) from points (P, 3) to the union of each limb's capsules (N, M, 7)."""
    out = np.empty((len(capsules), len(points)))
    step = _block(points, capsules)
    for i in range(0, len(capsules), step):
        out[i:i + step] = capsule_distance_grid(points, capsules[i:i + step])[0].min(axis=1)
    return out


@dataclass(frozen=True)
class _ClothMesh:
    centroids: np.ndarray
    by_quad: np.ndarray
    """The panels ordered quad by quad of the cloth's mesh, two per quad."""
    cover_points: np.ndarray
    """A 5 x 5 grid over the cloth's mid-plane; every centroid lies within `reach` of one."""
    reach: float


@lru_cache(maxsize=4)
def _cloth_mesh(thickness: float, sheet_resistance: float, divisions: tuple[int, int]) -> _ClothMesh:
    triangles, _ = layout.cloth_sheet(thickness, sheet_resistance, divisions)
    centroids = triangles.mean(axis=1)
    nx, ny = divisions
    # The sheet's nodes are graded towards its edges (`capsim.meshing.rectangle_sheet`).
    ix = np.searchsorted(layout.PLATE_SIZE[0] * (graded_nodes(nx) - 0.5), centroids[:, 0]) - 1
    iy = np.searchsorted(layout.PLATE_SIZE[1] * (graded_nodes(ny) - 0.5), centroids[:, 1]) - 1
    by_quad = np.argsort(ix * ny + iy, kind="stable")
    if not np.array_equal(np.bincount(ix * ny + iy, minlength=nx * ny), np.full(nx * ny, 2)):
        raise RuntimeError("the cloth mesh is not two triangles per quad")
    lo, hi = centroids.min(axis=0), centroids.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 5), np.linspace(lo[1], hi[1], 5), indexing="ij")
    cover = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, centroids[0, 2])])
    reach = np.linalg.norm(centroids[:, None] - cover[None], axis=-1).min(axis=1).max()
    return _ClothMesh(centroids, by_quad, cover, float(reach))


_PROBES = probe_points()
_N_PLATE = int(np.count_nonzero(_PROBES[:, 2] == 0.0))  # the plate's probes come first
_PLATE_PROBES_T = _PROBES[:_N_PLATE].T[:, :, None]  # (3, plate probes, 1)
_PLATE_INDEX = np.arange(_N_PLATE)[:, None]


@lru_cache(maxsize=None)
def _upper(k: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(k)


@lru_cache(maxsize=None)
def _symmetric(k: int) -> np.ndarray:
    """For every entry of a symmetric (K, K) matrix, row-major, its place in the upper triangle."""
    place = np.zeros((k, k), dtype=int)
    iu = _upper(k)
    place[iu] = place[iu[::-1]] = np.arange(len(iu[0]))
    return place.ravel()


def encode(change: np.ndarray) -> np.ndarray:
    """Upper triangle of a (..., K, K) network change, asinh-scaled: the surrogate's targets.

    A complex change (the wet cloth's) gives its real parts, then its imaginary parts.
    """
    iu = _upper(change.shape[-1])
    upper = change[..., iu[0], iu[1]]
    if np.iscomplexobj(change):
        upper = np.concatenate([upper.real, upper.imag], axis=-1)
    return np.arcsinh(upper / ASINH_SCALE)


def decode(targets: np.ndarray, k: int) -> np.ndarray:
    """Inverse of `encode`: symmetric (..., K, K) farads, complex when the targets hold two parts."""
    n = k * (k + 1) // 2
    values = np.sinh(targets) * ASINH_SCALE
    if targets.shape[-1] == 2 * n:
        values = values[..., :n] + 1j * values[..., n:]
    return values[..., _symmetric(k)].reshape(*targets.shape[:-1], k, k)


@dataclass(frozen=True, eq=False)
class Surrogate:
    """An ensemble of fitted MLPs, its standardisation, and the free-space network it adds to.

    It predicts the upper triangle of the change of the network seen from the electrodes and
    the limb (`capsim.circuit.Network.reduced`: the Maxwell matrix, complex for the wet cloth),
    as asinh(change / ASINH_SCALE); the circuit is solved afterwards, so strays and the body's
    coupling stay free parameters. `free_space` is the electrodes' free-space network (6, 6).
    The members' predictions are averaged in the encoded space.
    """

    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray
    members: tuple[tuple[tuple[np.ndarray, np.ndarray], ...], ...]
    """Per member, per layer: (weight (in, out), bias (out,))."""
    free_space: np.ndarray
    fitted_with: Mapping | None = None
    """The parameters it was fitted with (`fit_parameters`); None where the file has no record."""

    def predict(self, capsules: np.ndarray) -> np.ndarray:
        """The encoded targets (..., T) for limbs (..., M, 7)."""
        cloth = np.iscomplexobj(self.free_space)  # the wet cloth's network is complex
        if cloth and self.fitted_with is None:
            raise ValueError("a wet-cloth surrogate needs the record of the cloth it was fitted with")
        inputs = features(capsules, self.fitted_with if cloth else None)
        inputs -= self.input_mean
        inputs /= self.input_std
        y = self._ensemble(inputs.reshape(-1, inputs.shape[-1]).astype(np.float32)).astype(float)
        y *= self.output_std
        y += self.output_mean
        return y.reshape(*inputs.shape[:-1], -1)

    def maxwell(self, capsules: np.ndarray) -> np.ndarray:
        """The network (..., 7, 7) with the limb (last node) present; complex for the wet cloth."""
        k = len(self.free_space) + 1
        matrix = decode(self.predict(capsules), k)
        matrix[..., :-1, :-1] += self.free_space
        return matrix

    @cached_property
    def _ensemble(self) -> Ensemble:
        return Ensemble(self.members)

    def save(self, path) -> None:
        """Write the surrogate to an .npz file (atomically)."""
        from capsim.fileio import atomic_savez

        arrays = {
            "input_mean": self.input_mean, "input_std": self.input_std,
            "output_mean": self.output_mean, "output_std": self.output_std,
            "free_space": self.free_space,
            "shape": np.array([len(self.members), len(self.members[0])]),
        }
        if self.fitted_with is not None:
            arrays["fitted_with"] = np.array(json.dumps(dict(self.fitted_with), sort_keys=True))
        for m, layers in enumerate(self.members):
            for i, (w, b) in enumerate(layers):
                arrays[f"w{m}_{i}"], arrays[f"b{m}_{i}"] = w, b
        atomic_savez(path, **arrays)

    @classmethod
    def load(cls, path) -> "Surrogate":
        """Read a surrogate written by `save`; its `fitted_with` from the file, else from a sidecar
        `<name>.json` ({"npz_sha256": ..., "fitted_with": {...}}) that names this file's sha256."""
        with open(path, "rb") as handle:
            raw = handle.read()
        fitted_with = None
        sidecar = _sidecar(path)
        if sidecar is not None and sidecar.is_file():
            record = json.loads(sidecar.read_text())
            if record.get("npz_sha256") == hashlib.sha256(raw).hexdigest():
                fitted_with = record["fitted_with"]
        import io

        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            if "fitted_with" in data.files:
                fitted_with = json.loads(str(data["fitted_with"]))
            n_members, n_layers = (int(v) for v in data["shape"])
            members = tuple(
                tuple((data[f"w{m}_{i}"], data[f"b{m}_{i}"]) for i in range(n_layers)) for m in range(n_members)
            )
            return cls(data["input_mean"], data["input_std"], data["output_mean"], data["output_std"],
                       members, data["free_space"], fitted_with)


def geometry_name(cover: str) -> str:
    """Which fitted surrogate a cover uses: the gown only changes the limb's effective size."""
    return "cloth" if cover == "wet_cloth" else "bare"


def surrogate_path(geometry: str):
    """Where the package keeps the fitted surrogate of 'bare' or 'cloth' geometry."""
    return resources.fastpath_file(geometry)


def _sidecar(path):
    """The record beside a surrogate file (`Surrogate.load`), or None where it has no name."""
    name = getattr(path, "name", None)
    return None if name is None else path.parent / (name[: -len(".npz")] + ".json" if name.endswith(".npz") else name + ".json")


@lru_cache(maxsize=None)
def shipped_surrogate(geometry: str) -> Surrogate:
    """The surrogate shipped with the package for 'bare' or 'cloth' geometry."""
    path = surrogate_path(geometry)
    if not path.is_file():
        raise FileNotFoundError(
            f"no fitted fast path for {geometry!r} geometry; run `python -m capsim.fastpath_fit`"
        )
    return Surrogate.load(path)


CHUNK = 2048
"""Poses per vectorised block (keeps the working arrays in cache)."""


LAYOUT_FIELDS = ("ELECTRODE_SIZE", "PITCH_X", "PITCH_Y", "PLATE_SIZE")
"""The layout (`capsim.layout`) every surrogate holds for."""
CLOTH_FIELDS = ("cloth_thickness", "cloth_sheet_resistance", "cloth_contact_conductance", "frequency")
"""The sensor parameters the wet cloth's surrogate holds for (and, not compared, its mesh's
`cloth_divisions`, on which its features are computed)."""


def fit_parameters(sensor) -> dict:
    """What a surrogate fitted to `sensor`'s geometry depends on, as JSON-able values: the
    geometry ('bare' or 'cloth'), the layout, and for the wet cloth the cloth, the frequency and
    the cloth's mesh divisions. The strays, the body's coupling and the gown stay free."""
    geometry = geometry_name(sensor.cover)
    params = {"geometry": geometry, **{name: _plain(getattr(layout, name)) for name in LAYOUT_FIELDS}}
    if geometry == "cloth":
        params.update({name: float(getattr(sensor, name)) for name in CLOTH_FIELDS})
        params["cloth_divisions"] = [int(n) for n in sensor.resolution.cloth_divisions]
    return params


def _plain(value):
    return [float(v) for v in value] if isinstance(value, (tuple, list)) else float(value)


def check_fit(surrogate: Surrogate, sensor) -> None:
    """Refuse a sensor other than the one `surrogate` was fitted to (`fit_parameters`, less the
    cloth's mesh divisions), naming the parameters that differ."""
    if surrogate.fitted_with is None:
        raise ValueError(
            "the fast path's file has no record of the parameters it was fitted with; refit it "
            "(python -m capsim.fastpath_fit) or use method='reference'"
        )
    wanted = fit_parameters(sensor)
    changed = [
        f"{name} ({surrogate.fitted_with.get(name)!r} fitted, {value!r} asked)"
        for name, value in wanted.items()
        if name != "cloth_divisions" and surrogate.fitted_with.get(name) != value
    ]
    if changed:
        raise ValueError(
            f"the {wanted['geometry']} fast path was fitted with other parameters; {', '.join(changed)} differ: "
            "use method='reference'"
        )


def capacitance(sensor, capsules: np.ndarray, mode: str) -> np.ndarray:
    """Fast per-electrode capacitance (..., 6), farads, of capsules (..., M, 7) as
    `capsim.sensor.Sensor.capacitance` checked them (finite, radii > 0); see there."""
    batch = capsules.shape[:-2]
    flat = capsules.reshape(math.prod(batch), *capsules.shape[-2:])
    if len(flat) == 0:
        return np.zeros((*batch, 6))
    if len(flat) <= CHUNK:
        return _capacitance(sensor, flat, mode).reshape(*batch, 6)
    parts = [_capacitance(sensor, flat[i:i + CHUNK], mode) for i in range(0, len(flat), CHUNK)]
    return np.concatenate(parts).reshape(*batch, 6)


FIT_RANGE = 0.2
"""Metres from the sensor origin to the limb's surface within which the surrogate answers on its
own. Its training poses (`capsim.limb_poses.TRAINING_RANGES`) put the limb up to 18 cm below the
plate and 13 cm to the side; there the limb adds ~0.4 count to a pin, and its change keeps
falling about as the inverse square of the distance (0.37, 0.25, 0.17 count at 20, 25, 30 cm,
bare plate)."""


def far_field(capsules: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Limbs (N, M, 7) beyond FIT_RANGE moved straight towards the sensor origin until their
    nearest surface point is FIT_RANGE away, and the factor (N,) on their change: (FIT_RANGE / d)^2
    at a distance d beyond it, 1 within it.

    Outside the fitted region the surrogate is not asked to extrapolate: the change of a limb at
    d is that of the same limb at FIT_RANGE, decayed as the inverse square of the distance, which
    goes to the free-space reading far away (1e-4 count at 10 m; the surrogate's own answer there
    was off by 1.6 counts, and by thousands at 1 km).
    """
    along, distance = capsule_distance(np.zeros(3), capsules)
    d = distance.min(axis=-1)
    far = d > FIT_RANGE
    if not far.any():
        return capsules, np.ones(len(capsules))
    k = np.argmin(distance[far], axis=-1)
    rows = np.flatnonzero(far)
    start, end = capsules[rows, k, :3], capsules[rows, k, 3:6]
    towards = start + along[rows, k, None] * (end - start)  # the axis point nearest the origin
    unit = towards / np.linalg.norm(towards, axis=-1, keepdims=True)
    shift = -(d[far] - FIT_RANGE)[:, None] * unit
    moved = capsules.copy()
    moved[far, :, :3] += shift[:, None, :]
    moved[far, :, 3:6] += shift[:, None, :]
    scale = np.ones(len(capsules))
    scale[far] = (FIT_RANGE / d[far]) ** 2
    return moved, scale


@lru_cache(maxsize=64)
def _free_readings(surrogate: Surrogate, sensor, mode: str) -> np.ndarray:
    """`sensor`'s readings (6,) in free space through `surrogate`'s network, once `check_fit` passes."""
    check_fit(surrogate, sensor)
    readings = measure(sensor, surrogate.free_space, False, mode)
    readings.flags.writeable = False
    return readings


def _capacitance(sensor, capsules: np.ndarray, mode: str) -> np.ndarray:
    surrogate = shipped_surrogate(geometry_name(sensor.cover))
    free = _free_readings(surrogate, sensor, mode)
    if capsules.shape[-2] == 0:
        return np.tile(free, (len(capsules), 1))
    moved, scale = far_field(capsules)
    readings = measure(sensor, surrogate.maxwell(sensor.effective_capsules(moved)), True, mode)
    if not np.all(np.isfinite(readings)):
        raise ValueError("a limb pose lies outside the fast path's fitted range (the circuit has no finite "
                         "solution there); use method='reference'")
    return free + scale[:, None] * (readings - free)

