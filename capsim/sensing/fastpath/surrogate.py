"""Fast path of the sensor model: a surrogate of the reference solver plus the exact circuit.

The reference boundary-element solve gives, for a limb pose, the Maxwell matrix of the
conductors (six electrodes, the limb). Its limb-induced change is a smooth function of the
limb geometry near the sensor. The fast path describes that geometry by the limb's signed
distance, direction and radius at fixed probe points around the plate and maps it with an
ensemble of small multilayer perceptrons, fitted to reference solves
(`python -m capsim.fastpath_fit`), to the Maxwell-matrix change; the measurement circuit
(grounded or floating neighbours, pin strays, body-to-earth coupling) is then solved exactly,
batched. The wet cloth is a distributed RC sheet; its nodes carry no external current, so
they are eliminated exactly at the touch-sense frequency (`capsim.sensing.circuit.Network.reduced`)
and its surrogate predicts the complex change of that reduced network instead, leaving the
strays and the body's coupling free there too. The cloth's network is not smooth in the pose:
a panel's contact with the skin switches on at a distance, so that surrogate also sees the
cloth's contact pattern, computed by the reference's own rule (`cloth_features`). The inputs
are computed in `capsim.sensing.fastpath.features` (re-exported here), the networks evaluated in
`capsim.sensing.fastpath.ensemble`. Weights ship in capsim/data/ and load with `allow_pickle=False`.

A fitted file records the parameters it was fitted with (`fit_parameters`: the layout, and for
the wet cloth the cloth and the frequency); `capacitance` compares them with those of the
sensor that asks and refuses a mismatch. The shipped files predate that record and keep it in
a sidecar JSON beside them, tied to the file by its sha256 (so the files' bytes, which
datasets record, are unchanged).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from capsim import fileio, resources
from capsim.geometry import capsule_distance
from capsim.sensing import layout
from capsim.sensing.circuit import circuit_loading, loaded_readings, measure
from capsim.sensing.fastpath.ensemble import Ensemble
from capsim.sensing.fastpath.features import features

ASINH_SCALE = 1e-15
"""Farads; targets are asinh(value / scale): relative above ~1 fF, absolute below."""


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
    the limb (`capsim.sensing.circuit.Network.reduced`: the Maxwell matrix, complex for the wet cloth),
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
        x = np.divide(inputs, self.input_std, out=np.empty(inputs.shape, np.float32))  # single precision
        y = self._ensemble(x.reshape(-1, x.shape[-1])) * self.output_std
        y += self.output_mean
        return y.reshape(*inputs.shape[:-1], -1)

    def change(self, capsules: np.ndarray) -> np.ndarray:
        """The limbs' (..., M, 7) change of the network (..., 7, 7), limb last; complex for the wet cloth."""
        return decode(self.predict(capsules), len(self.free_space) + 1)

    def maxwell(self, capsules: np.ndarray) -> np.ndarray:
        """The network (..., 7, 7) with the limb (last node) present; complex for the wet cloth."""
        matrix = self.change(capsules)
        matrix[..., :-1, :-1] += self.free_space
        return matrix

    @cached_property
    def _ensemble(self) -> Ensemble:
        return Ensemble(self.members)

    def save(self, path) -> None:
        """Write the surrogate to an .npz file (atomically)."""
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
        fileio.atomic_savez(path, **arrays)

    @classmethod
    def load(cls, path) -> "Surrogate":
        """Read a surrogate written by `save`; its `fitted_with` from the file, else from a sidecar
        `<name>.json` ({"npz_sha256": ..., "fitted_with": {...}}) that names this file's sha256.
        A damaged, truncated or foreign file is a ValueError of one line naming it."""
        try:
            return cls._read(path)
        except FileNotFoundError:
            raise
        except (OSError, ValueError, KeyError, AttributeError, TypeError) as error:
            reason = " ".join(str(error).split()) or type(error).__name__
            raise ValueError(f"{path} is not a readable fast-path file ({reason}); reinstall capsim, or refit it "
                             "with python -m capsim.fastpath_fit") from None

    @classmethod
    def _read(cls, path) -> "Surrogate":
        with open(path, "rb") as handle:
            raw = handle.read()
        fitted_with = None
        sidecar = _sidecar(path)
        if sidecar is not None and sidecar.is_file():
            record = json.loads(sidecar.read_text())
            if record.get("npz_sha256") == hashlib.sha256(raw).hexdigest():
                fitted_with = record["fitted_with"]
        data = fileio.load_arrays(io.BytesIO(raw))
        if "fitted_with" in data:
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
"""The layout (`capsim.sensing.layout`) every surrogate holds for."""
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
    `capsim.sensing.sensor.Sensor.capacitance` checked them (finite, radii > 0); see there."""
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
own. Its training poses (`capsim.sensing.limb_samples.TRAINING_RANGES`) put the limb up to 18 cm below the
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


def _surely_within_fit(capsules: np.ndarray) -> bool:
    """Whether a single limb (1, M, 7) has a surface point surely within FIT_RANGE of the sensor
    origin, so that `far_field` would leave it; in plain floats, faster than numpy on a few
    capsules. False for several limbs."""
    if len(capsules) != 1:
        return False
    for x0, y0, z0, x1, y1, z1, radius in capsules[0].tolist():
        ax, ay, az = x1 - x0, y1 - y0, z1 - z0
        t = min(max(-(x0 * ax + y0 * ay + z0 * az) / max(ax * ax + ay * ay + az * az, 1e-300), 0.0), 1.0)
        if math.hypot(x0 + t * ax, y0 + t * ay, z0 + t * az) - radius < FIT_RANGE - 1e-9:  # far above round-off
            return True
    return False


@dataclass(frozen=True)
class _Readout:
    """One sensor's circuit in one mode around a surrogate's network: the free-space readings
    (6,), and the free space with the circuit's loading over the free nodes (F, F), to which
    the limbs' change is added."""

    free: np.ndarray
    loaded: np.ndarray
    mode: str

    def readings(self, change: np.ndarray) -> np.ndarray:
        """The readings (N, 6) of networks changed by `change` (N, K, K)."""
        n = len(self.loaded)
        return loaded_readings(change[..., :n, :n] + self.loaded, self.mode)


@lru_cache(maxsize=64)
def _readout(surrogate: Surrogate, sensor, mode: str) -> _Readout:
    """`sensor`'s `_Readout` through `surrogate`'s network, once `check_fit` passes."""
    check_fit(surrogate, sensor)
    free = measure(sensor, surrogate.free_space, False, mode)
    loading, nodes = circuit_loading(sensor, len(surrogate.free_space) + 1, True, mode)
    loaded = loading.astype(surrogate.free_space.dtype)
    loaded[:-1, :-1] += surrogate.free_space
    for a in (free, loaded):
        a.flags.writeable = False
    return _Readout(free, loaded[:nodes, :nodes], mode)


def _capacitance(sensor, capsules: np.ndarray, mode: str) -> np.ndarray:
    surrogate = shipped_surrogate(geometry_name(sensor.cover))
    readout = _readout(surrogate, sensor, mode)
    if capsules.shape[-2] == 0:
        return np.tile(readout.free, (len(capsules), 1))
    moved, scale = (capsules, None) if _surely_within_fit(capsules) else far_field(capsules)
    readings = readout.readings(surrogate.change(sensor.effective_capsules(moved)))
    if not np.isfinite(readings).all():
        raise ValueError("a limb pose lies outside the fast path's fitted range (the circuit has no finite "
                         "solution there); use method='reference'")
    if moved is capsules:  # none moved
        return readings
    return readout.free + scale[:, None] * (readings - readout.free)
