"""The paper's pose estimator and the single-electrode height baseline, with their checkpoint.

Estimator: a window of h = 50 samples of the six electrodes' counts, flattened time-major to 300
inputs, through a fully connected 300 -> 400 -> 400 -> 400 -> 400 -> 4 network with ReLU after
every hidden layer, gives y = (p_y, p_z, theta_y, theta_z) [m, m, rad, rad].

Normalisation (stored with the model): each electrode's counts are standardised by that
channel's mean and standard deviation over the training samples, the same for all 50 time steps
of the window (a reading's statistics do not depend on its place in the window, so the 300
per-input statistics would be 50 noisy copies of these six); each label is standardised by its
own mean and standard deviation. The network sees and predicts standardised values.

Baseline (the predecessor's single-electrode estimator, height only): d = alpha / (x + beta),
where x is the window's mean reading of the two centre electrodes (1 and 4, the column at
x = 0 of the sensor) minus their mean free-space reading, in counts. alpha and beta are fitted
by least squares on p_z; predictions are clipped to the range of heights it was fitted on.

A checkpoint is a dict of plain tensors, numbers, strings, lists and dicts written by
`torch.save`, so `torch.load(path, weights_only=True)` reads it:
{"format", "config" (window, channels, hidden sizes, label names and units, sensor parameters),
"state_dict", "normalisation" (four float64 tensors), "baseline" (alpha, beta, ...), "info",
"checksum"}. The checksum (`checksum`) is the sha256 of everything else, tensors by their bytes;
`load_estimator` refuses a file whose contents do not match it, so a damaged file cannot load
with garbage weights. Checkpoints of the first format (FORMAT_UNCHECKED) carry none and are
refused too; `resave_checkpoint` upgrades one after checking its zip records' CRC-32.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import warnings
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.optimize
import torch
from torch import nn

from capsim import fileio
from capsim.constants import LABEL_NAMES, LABEL_UNITS, N_CHANNELS, WINDOW

__all__ = [
    "CENTRE_ELECTRODES",
    "FORMAT",
    "HIDDEN",
    "Estimator",
    "HeightBaseline",
    "Normalisation",
    "checksum",
    "load_estimator",
    "make_network",
    "resave_checkpoint",
]

FORMAT = "capsim-estimator/2"
FORMAT_UNCHECKED = "capsim-estimator/1"
"""The first format: the same contents without a checksum."""
HIDDEN = (400, 400, 400, 400)
CENTRE_ELECTRODES = (1, 4)
"""The two electrodes at the centre of the 3 x 2 grid (row-major numbering of capsim.sensing.sensor)."""


def make_network(window: int = WINDOW, channels: int = N_CHANNELS, hidden: Sequence[int] = HIDDEN) -> nn.Sequential:
    """The MLP window * channels -> hidden ... -> 4, ReLU after each hidden layer."""
    sizes = [window * channels, *hidden]
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], len(LABEL_NAMES)))


@dataclass(frozen=True)
class Normalisation:
    """Per-channel input and per-label output standardisation (float64 arrays, SI / counts)."""

    input_mean: np.ndarray
    """(channels,) mean reading of each electrode [counts]."""
    input_std: np.ndarray
    """(channels,) standard deviation of each electrode's reading [counts]; 1 for a constant one."""
    label_mean: np.ndarray
    """(4,) mean label [m, m, rad, rad]."""
    label_std: np.ndarray
    """(4,) standard deviation of each label [m, m, rad, rad]; 1 for a constant one."""

    @classmethod
    def fit(cls, readings: np.ndarray, labels: np.ndarray) -> Normalisation:
        """Statistics of samples of readings (n, channels) and labels (n, 4)."""
        readings, labels = np.asarray(readings, dtype=float), np.asarray(labels, dtype=float)
        if len(readings) == 0:
            raise ValueError("normalisation needs at least one sample")

        def std(x: np.ndarray) -> np.ndarray:
            s = x.std(axis=0)
            return np.where(s > 0, s, 1.0)

        return cls(readings.mean(axis=0), std(readings), labels.mean(axis=0), std(labels))


@dataclass(frozen=True)
class HeightBaseline:
    """d = alpha / (x + beta): the single-electrode height estimator (p_z only)."""

    alpha: float
    """Numerator [m * counts]."""
    beta: float
    """Offset of the reading increase [counts]."""
    free_space_counts: float
    """Mean free-space reading of the centre electrodes [counts], subtracted from their reading."""
    p_z_range: tuple[float, float]
    """Heights [m] it was fitted on; predictions are clipped to them."""
    electrodes: tuple[int, ...] = CENTRE_ELECTRODES
    """Electrodes whose mean reading is used."""

    @staticmethod
    def increase(windows: np.ndarray, free_space_counts: float,
                 electrodes: Sequence[int] = CENTRE_ELECTRODES) -> np.ndarray:
        """x (...,): mean over the window and the electrodes, minus the free-space reading [counts]."""
        w = np.asarray(windows)
        return w[..., list(electrodes)].mean(axis=(-1, -2)) - free_space_counts

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """p_z (...,) [m] of windows (..., h, 6) of counts."""
        x = self.increase(windows, self.free_space_counts, self.electrodes)
        with np.errstate(divide="ignore"):
            d = self.alpha / np.maximum(x + self.beta, 0.0)
        return np.clip(d, *self.p_z_range)

    @classmethod
    def fit(cls, increase: np.ndarray, p_z: np.ndarray, free_space_counts: float,
            electrodes: Sequence[int] = CENTRE_ELECTRODES) -> HeightBaseline:
        """Least-squares alpha, beta from reading increases x (n,) [counts] and heights p_z (n,) [m].

        Starts from the straight-line fit of 1 / d = x / alpha + beta / alpha to heights above 1 cm;
        beta is kept above -min(x) so that the model stays finite on the data.
        """
        x, d = np.asarray(increase, dtype=float), np.asarray(p_z, dtype=float)
        if x.shape != d.shape or x.ndim != 1 or len(x) < 2:
            raise ValueError(f"the baseline needs matching 1-D increase and p_z with >= 2 samples, "
                             f"got {x.shape}, {d.shape}")
        beta_min = max(0.0, -x.min()) + 1e-3
        far = d > 0.01
        slope, intercept = np.polyfit(x[far], 1.0 / d[far], 1) if far.sum() >= 2 else (0.0, 0.0)
        beta0 = max(intercept / slope, 2 * beta_min) if slope > 0 else 2 * beta_min
        alpha0 = 1.0 / slope if slope > 0 else max(d.mean(), 1e-3) * (x.mean() + beta0)
        fit = scipy.optimize.least_squares(
            lambda p: p[0] / (x + p[1]) - d, [alpha0, beta0], bounds=([1e-12, beta_min], [np.inf, np.inf]), x_scale="jac"
        )
        alpha, beta = (float(v) for v in fit.x)
        return cls(alpha, beta, float(free_space_counts), (float(d.min()), float(d.max())),
                   tuple(int(e) for e in electrodes))


class Estimator:
    """The trained network with its normalisation, sensor parameters and baseline; CPU inference."""

    def __init__(self, network: nn.Module, normalisation: Normalisation, sensor: Mapping, baseline: HeightBaseline,
                 window: int = WINDOW, channels: int = N_CHANNELS, hidden: Sequence[int] = HIDDEN,
                 info: Mapping | None = None) -> None:
        self.network = network.cpu().eval()
        self.normalisation = normalisation
        self.sensor = dict(sensor)
        self.baseline = baseline
        self.window, self.channels, self.hidden = int(window), int(channels), tuple(int(n) for n in hidden)
        self.info = dict(info or {})
        as_tensor = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self._in = (as_tensor(normalisation.input_mean), as_tensor(normalisation.input_std))
        self._out = (as_tensor(normalisation.label_mean), as_tensor(normalisation.label_std))

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """y (..., 4) [m, m, rad, rad] of windows (..., h, channels) of counts."""
        w = np.asarray(windows)
        if w.shape[-2:] != (self.window, self.channels):
            raise ValueError(f"windows must have shape (..., {self.window}, {self.channels}), got {w.shape}")
        x = torch.from_numpy(w.reshape(-1, self.window, self.channels).astype(np.float32))
        with torch.inference_mode():
            x = ((x - self._in[0]) / self._in[1]).reshape(len(x), -1)
            y = self.network(x) * self._out[1] + self._out[0]
        return y.double().numpy().reshape(*w.shape[:-2], len(LABEL_NAMES))

    def checkpoint(self) -> dict:
        """The checkpoint dict with its checksum (see the module docstring)."""
        to_tensor = lambda a: torch.tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
        baseline = asdict(self.baseline)
        baseline["p_z_range"], baseline["electrodes"] = list(baseline["p_z_range"]), list(baseline["electrodes"])
        checkpoint = {
            "format": FORMAT,
            "config": {
                "window": self.window, "channels": self.channels, "hidden": list(self.hidden),
                "label_names": list(LABEL_NAMES), "label_units": list(LABEL_UNITS), "sensor": self.sensor,
            },
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.network.state_dict().items()},
            "normalisation": {k: to_tensor(v) for k, v in asdict(self.normalisation).items()},
            "baseline": baseline,
            "info": self.info,
        }
        checkpoint["checksum"] = checksum(checkpoint)
        return checkpoint

    def save(self, path: str | Path) -> None:
        """Write the checkpoint atomically with torch.save (OSError naming `path` if the disk refuses)."""
        fileio.atomic_torch_save(path, self.checkpoint())


def _contents(value):
    """A JSON-able picture of a checkpoint's value: tensors by dtype, shape and sha256 of their bytes."""
    if isinstance(value, torch.Tensor):
        tensor = value.detach().cpu().contiguous()
        return {"dtype": str(tensor.dtype), "shape": list(tensor.shape),
                "sha256": hashlib.sha256(tensor.numpy().tobytes()).hexdigest()}
    if isinstance(value, Mapping):
        return {str(key): _contents(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_contents(item) for item in value]
    return value


def checksum(checkpoint: Mapping) -> str:
    """sha256 of a checkpoint's contents but its "checksum" entry: every tensor's dtype, shape and
    bytes, every other value as sorted JSON."""
    contents = _contents({key: value for key, value in checkpoint.items() if key != "checksum"})
    return hashlib.sha256(json.dumps(contents, sort_keys=True).encode()).hexdigest()


def _first_sentence(error: BaseException) -> str:
    text = str(error).strip().splitlines()[0] if str(error).strip() else ""
    return f"{type(error).__name__}: {text.split('. ')[0][:120]}" if text else type(error).__name__


def _read_checkpoint(path: Path) -> dict:
    """The checkpoint dict of a file (weights only, torch's warnings silenced); ValueError with one
    line if it is no zip archive, a plain pickle, holds objects beyond plain values, or is damaged."""
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as handle:
            start = handle.read(1)
        if start == b"\x80":
            raise ValueError(f"{path} is a plain pickle, not a checkpoint: refused unread (unpickling can run code)")
        raise ValueError(f"{path} is not a checkpoint: no zip archive (truncated, or another kind of file)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        if "weights only" in str(error).lower():
            raise ValueError(f"{path} holds Python objects beyond tensors and plain values: refused "
                             "(a checkpoint has none)") from None
        raise ValueError(f"{path} is damaged or not a checkpoint ({_first_sentence(error)})") from None
    except Exception as error:  # noqa: BLE001 - damaged bytes raise whatever the reader meets first
        raise ValueError(f"{path} is damaged or not a checkpoint ({_first_sentence(error)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") not in (FORMAT, FORMAT_UNCHECKED):
        raise ValueError(f"{path} is not a {FORMAT} checkpoint")
    return ckpt


def _verified(ckpt: dict, path: Path) -> dict:
    if ckpt["format"] == FORMAT_UNCHECKED:
        raise ValueError(f"{path} is a {FORMAT_UNCHECKED} checkpoint, which carries no checksum; re-save it once "
                         "with capsim.learning.network.resave_checkpoint")
    try:
        matches = ckpt.get("checksum") == checksum(ckpt)
    except (TypeError, ValueError, RuntimeError):  # values a checkpoint cannot hold
        matches = False
    if not matches:
        raise ValueError(f"{path} is damaged: its contents do not match the checksum it was saved with")
    return ckpt


def load_estimator(path: str | Path, expect_window: int = WINDOW, expect_channels: int = N_CHANNELS,
                   expect_sensor: Mapping | None = None) -> Estimator:
    """Read a checkpoint (weights only) and verify its checksum; refuse one for another window size,
    number of electrodes or, when `expect_sensor` is given, other values of those sensor parameters.
    Every refusal is a ValueError of one line (FileNotFoundError where there is no file)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    return _estimator(_verified(_read_checkpoint(path), path), path, expect_window, expect_channels, expect_sensor)


def resave_checkpoint(path: str | Path, out: str | Path | None = None) -> Path:
    """Write a checkpoint of the first format (no checksum) again with its checksum, to `out`
    (default: in place); its tensors are unchanged. The zip records' CRC-32 are checked first, so
    a file damaged since it was written is refused. Returns where it was written."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    ckpt = _read_checkpoint(path)
    with zipfile.ZipFile(path) as archive:
        bad = archive.testzip()
    if bad is not None:
        raise ValueError(f"{path} is damaged: the CRC-32 of its record {bad} does not match")
    config = ckpt.get("config") if isinstance(ckpt.get("config"), dict) else {}
    estimator = _estimator(ckpt, path, config.get("window"), config.get("channels"), None)
    target = path if out is None else Path(out)
    estimator.save(target)
    return target


def _estimator(ckpt: dict, path: Path, expect_window: int, expect_channels: int,
               expect_sensor: Mapping | None) -> Estimator:
    """The Estimator of a checkpoint dict, checked against the expected window, channels and sensor."""
    try:
        config, norm, base = ckpt["config"], ckpt["normalisation"], dict(ckpt["baseline"])
        window, channels, hidden, sensor = config["window"], config["channels"], config["hidden"], config["sensor"]
        normalisation = Normalisation(**{k: norm[k].numpy() for k in
                                         ("input_mean", "input_std", "label_mean", "label_std")})
        base["p_z_range"], base["electrodes"] = tuple(base["p_z_range"]), tuple(base["electrodes"])
        baseline = HeightBaseline(**base)
    except (KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{path} is an incomplete checkpoint ({error!r} missing or malformed)") from None
    if window != expect_window:
        raise ValueError(f"{path} is a model for windows of {window} samples, expected {expect_window}")
    if channels != expect_channels:
        raise ValueError(f"{path} is a model for {channels} electrodes, expected {expect_channels}")
    for key, value in (expect_sensor or {}).items():
        if sensor.get(key) != value:
            raise ValueError(f"{path} is a model for a sensor with {key} = {sensor.get(key)!r}, expected {value!r}")
    network = make_network(window, channels, hidden)
    try:
        network.load_state_dict(ckpt["state_dict"])
    except (KeyError, RuntimeError) as error:
        raise ValueError(f"{path}: weights do not fit the network ({str(error).splitlines()[0]})") from None
    return Estimator(network, normalisation, sensor, baseline, window, channels, hidden, ckpt.get("info"))
