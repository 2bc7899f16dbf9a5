"""Fast path of the sensor model: a surrogate of the reference solver plus the exact circuit.

The reference boundary-element solve gives, for a limb pose, the Maxwell matrix of the
conductors (six electrodes, the limb). Its limb-induced change is a smooth function of the
limb geometry near the sensor. The fast path describes that geometry by the limb's signed
distance, direction and radius at fixed probe points around the plate and maps it with an
ensemble of small multilayer perceptrons, fitted to reference solves
(`python -m capsim.fastpath_fit`), to the Maxwell-matrix change; the measurement circuit
(grounded or floating neighbours, pin strays, body-to-earth coupling) is then solved exactly,
batched. The wet cloth is a distributed RC sheet; its nodes carry no external current, so
they are eliminated exactly at the touch-sense frequency (`capsim.sensor.Network.reduced`)
and its surrogate predicts the complex change of that reduced network instead, leaving the
strays and the body's coupling free there too. Weights ship in capsim/data/ and load with
`allow_pickle=False`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources

import numpy as np


ASINH_SCALE = 1e-15
"""Farads; targets are asinh(value / scale): relative above ~1 fF, absolute below."""


def probe_points() -> np.ndarray:
    """Probe points (P, 3), sensor frame: the plate plane and three layers below it.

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


def features(capsules: np.ndarray) -> np.ndarray:
    """Surrogate inputs (..., F): the limb's geometry seen from the probes.

    For every probe: the signed distance to the limb surface, log-scaled (cm); for the probes
    on the plate also the direction to the closest surface point and the radius of the
    capsule it lies on (local orientation and curvature).
    """
    capsules = np.asarray(capsules, dtype=np.float32)  # ample for distances of 0.1 mm and up
    batch = capsules.shape[:-2]
    flat = capsules.reshape(int(np.prod(batch)), 1, *capsules.shape[-2:])  # (N, 1, M, 7)
    probes = _PROBES[None, :, None, :]  # (1, P, 1, 3)
    p0, axis, radius = flat[..., :3], flat[..., 3:6] - flat[..., :3], flat[..., 6]
    rel = probes - p0
    length_sq = np.maximum(np.einsum("...d,...d->...", axis, axis), 1e-30)
    t = np.clip(np.einsum("...d,...d->...", rel, axis) / length_sq, 0.0, 1.0)
    offset = rel - t[..., None] * axis
    centre_dist = np.sqrt(np.einsum("...d,...d->...", offset, offset))
    surface = centre_dist - radius
    sdf = surface.min(axis=-1)
    # The capsule nearest to each plate probe gives its direction and radius.
    rows, probes = np.arange(len(flat))[:, None], _PLATE_PROBES[None, :]
    nearest = np.argmin(surface[:, _PLATE_PROBES], axis=-1)  # (N, plate probes)
    direction = offset[rows, probes, nearest] / np.maximum(centre_dist[rows, probes, nearest], 1e-12)[..., None]
    local_radius = radius[rows, 0, nearest]
    # On the plate the limb is never touched (sdf > 0) and the readings follow log(gap);
    # below it a probe may lie inside the limb, so a signed, log-like asinh.
    out = np.concatenate(
        [
            np.log(np.maximum(sdf[:, _ON_PLATE], 1e-4) / 0.01),
            np.arcsinh(sdf[:, ~_ON_PLATE] / 0.01),
            direction.reshape(len(flat), -1),
            np.log(local_radius / 0.05),
        ],
        axis=-1,
    )
    return out.reshape(*batch, out.shape[-1]).astype(float)


_PROBES = probe_points().astype(np.float32)
_ON_PLATE = _PROBES[:, 2] == 0.0
_PLATE_PROBES = np.flatnonzero(_ON_PLATE)


@lru_cache(maxsize=None)
def _upper(k: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(k)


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
    iu = _upper(k)
    values = np.sinh(targets) * ASINH_SCALE
    if targets.shape[-1] == 2 * len(iu[0]):
        values = values[..., : len(iu[0])] + 1j * values[..., len(iu[0]):]
    out = np.zeros((*targets.shape[:-1], k, k), dtype=values.dtype)
    out[..., iu[0], iu[1]] = values
    out[..., iu[1], iu[0]] = values
    return out


@dataclass(frozen=True)
class Surrogate:
    """An ensemble of fitted MLPs, its standardisation, and the free-space network it adds to.

    It predicts the upper triangle of the change of the network seen from the electrodes and
    the limb (`capsim.sensor.Network.reduced`: the Maxwell matrix, complex for the wet cloth),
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

    def predict(self, capsules: np.ndarray) -> np.ndarray:
        """The encoded targets (..., T) for limbs (..., M, 7)."""
        inputs = ((features(capsules) - self.input_mean) / self.input_std).astype(np.float32)
        x = inputs.reshape(-1, inputs.shape[-1])
        # All members at once: their first layers side by side, the rest as batched matmuls.
        # numpy has the lower call overhead for a few poses, torch the faster kernels for many.
        y = self._mlp_torch(x) if len(x) > SMALL_BATCH else self._mlp_numpy(x)
        return y.astype(float).reshape(*inputs.shape[:-1], -1) * self.output_std + self.output_mean

    def _mlp_numpy(self, x: np.ndarray) -> np.ndarray:
        (w0, b0), hidden, (wl, bl) = self._stacked_numpy
        h = np.maximum(x @ w0 + b0, 0.0).reshape(len(x), len(self.members), -1).transpose(1, 0, 2)
        for w, b in hidden:
            h = np.maximum(np.matmul(h, w) + b, 0.0)
        return (np.matmul(h, wl) + bl).mean(axis=0)

    def _mlp_torch(self, x: np.ndarray) -> np.ndarray:
        import torch

        first, hidden, last = self._stacked
        with torch.inference_mode():
            h = torch.addmm(first[1], torch.from_numpy(x), first[0]).relu_()
            h = h.reshape(len(h), len(self.members), -1).transpose(0, 1)
            for w, b in hidden:
                h = torch.baddbmm(b, h, w).relu_()
            return torch.baddbmm(last[1], h, last[0]).mean(dim=0).numpy()

    def maxwell(self, capsules: np.ndarray) -> np.ndarray:
        """The network (..., 7, 7) with the limb (last node) present; complex for the wet cloth."""
        k = len(self.free_space) + 1
        matrix = decode(self.predict(capsules), k)
        matrix[..., :-1, :-1] += self.free_space
        return matrix

    @cached_property
    def _stacked(self) -> tuple:
        """Single-precision torch weights (the networks were fitted in single precision),
        stacked over members: first layer (in, members * width), then (members, in, out)."""
        import torch

        def f32(a: np.ndarray):
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

        first = (f32(np.concatenate([m[0][0] for m in self.members], axis=1)),
                 f32(np.concatenate([m[0][1] for m in self.members])))
        stack = [
            (f32(np.stack([m[i][0] for m in self.members])), f32(np.stack([m[i][1] for m in self.members])[:, None, :]))
            for i in range(1, len(self.members[0]))
        ]
        return first, stack[:-1], stack[-1]

    @cached_property
    def _stacked_numpy(self) -> tuple:
        """`_stacked` as numpy arrays (sharing the memory)."""
        (w0, b0), hidden, (wl, bl) = self._stacked
        return (w0.numpy(), b0.numpy()), [(w.numpy(), b.numpy()) for w, b in hidden], (wl.numpy(), bl.numpy())

    def save(self, path) -> None:
        """Write the surrogate to an .npz file (atomically)."""
        from capsim.fileio import atomic_savez

        arrays = {
            "input_mean": self.input_mean, "input_std": self.input_std,
            "output_mean": self.output_mean, "output_std": self.output_std,
            "free_space": self.free_space,
            "shape": np.array([len(self.members), len(self.members[0])]),
        }
        for m, layers in enumerate(self.members):
            for i, (w, b) in enumerate(layers):
                arrays[f"w{m}_{i}"], arrays[f"b{m}_{i}"] = w, b
        atomic_savez(path, **arrays)

    @classmethod
    def load(cls, path) -> "Surrogate":
        """Read a surrogate written by `save`."""
        with np.load(path, allow_pickle=False) as data:
            n_members, n_layers = (int(v) for v in data["shape"])
            members = tuple(
                tuple((data[f"w{m}_{i}"], data[f"b{m}_{i}"]) for i in range(n_layers)) for m in range(n_members)
            )
            return cls(data["input_mean"], data["input_std"], data["output_mean"], data["output_std"],
                       members, data["free_space"])


def geometry_name(cover: str) -> str:
    """Which fitted surrogate a cover uses: the gown only changes the limb's effective size."""
    return "cloth" if cover == "wet_cloth" else "bare"


def surrogate_path(geometry: str):
    """Where the package keeps the fitted surrogate of 'bare' or 'cloth' geometry."""
    return resources.files("capsim") / "data" / f"fastpath_{geometry}.npz"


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
SMALL_BATCH = 64
"""Up to this many poses the surrogate runs in numpy, beyond it in torch."""


def capacitance(sensor, capsules: np.ndarray, mode: str) -> np.ndarray:
    """Fast per-electrode capacitance (..., 6), farads; see `capsim.sensor.Sensor.capacitance`."""
    batch = capsules.shape[:-2]
    flat = capsules.reshape(int(np.prod(batch)), *capsules.shape[-2:])
    if len(flat) == 0:
        return np.zeros((*batch, 6))
    parts = [_capacitance(sensor, flat[i:i + CHUNK], mode) for i in range(0, len(flat), CHUNK)]
    return np.concatenate(parts).reshape(*batch, 6)


def _capacitance(sensor, capsules: np.ndarray, mode: str) -> np.ndarray:
    from capsim.sensor import measure

    _check_fitted_cloth(sensor)
    surrogate = shipped_surrogate(geometry_name(sensor.cover))
    batch = capsules.shape[:-2]
    if capsules.shape[-2] == 0:
        free = np.broadcast_to(surrogate.free_space, (*batch, *surrogate.free_space.shape))
        return measure(sensor, free, False, mode)
    return measure(sensor, surrogate.maxwell(sensor.effective_capsules(capsules)), True, mode)


CLOTH_FIELDS = ("cloth_thickness", "cloth_sheet_resistance", "cloth_contact_conductance", "frequency")
"""The wet cloth's surrogate holds for the cloth and the frequency it was fitted with."""


def _check_fitted_cloth(sensor) -> None:
    """Refuse a wet cloth other than the one the surrogate was fitted to."""
    from capsim.sensor import Sensor

    if sensor.cover != "wet_cloth":
        return
    changed = [name for name in CLOTH_FIELDS if getattr(sensor, name) != getattr(Sensor, name)]  # the defaults
    if changed:
        raise ValueError(
            f"the wet-cloth fast path was fitted with the default cloth; {', '.join(changed)} differ: "
            "use method='reference'"
        )
