"""Algorithm 1 datasets on disk: continuous 100 Hz streams of readings and labels; windows on the fly.

Data collection moves the sensor continuously from target to target over each limb location, so a
location is one stream of samples. Every sample is stored once; a window of h samples ends at
every sample t >= h - 1 of a stream and pairs (readings[t - h + 1 : t + 1], labels[t]), the
paper's (c_{t-h+1:t}, y_t). Windows never span two locations.

Layout of a dataset folder::

    DIR/meta.json                  configuration (`write_meta`)
    DIR/<location>/<a>-<b>.npz     iterations a .. b-1 of the location (six digits each)

A location's part files tile its iterations 0 .. N-1 without overlap and are consecutive pieces
of its one continuous stream, so a collector may write a location whole or a chunk of iterations
at a time (`write_part`), and a resumed collection skips what `stored_ranges` lists. Files are
written atomically: a part is either complete or absent. Each part (npz, no pickled objects):

=========  ==============  ===============================================================
readings   (T, 6) uint16   Teensy counts, electrodes in `capsim.sensing.sensor` order (row-major)
labels     (T, 4) float64  y_t = (p_y, p_z, theta_y, theta_z) of every sample [m, m, rad, rad]
iteration  (T,) int32      iteration of every sample: non-decreasing, in [a, b)
targets    (b-a, 4) f8     the target y_T of every iteration [m, m, rad, rad]
speeds     (b-a, 2) f8     translation [m/s] and rotation [rad/s] speed of every iteration
=========  ==============  ===============================================================

A window's iteration is that of its last sample (the one its label belongs to); (location,
iteration) identifies the trajectory it belongs to.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capsim import __version__, fileio
from capsim.constants import (
    LABEL_NAMES,
    LABEL_UNITS,
    N_CHANNELS,
    SAMPLE_RATE_HZ,
    WINDOW,
)

__all__ = [
    "FORMAT",
    "Dataset",
    "Stream",
    "Windows",
    "load",
    "same_free_space",
    "stored_ranges",
    "write_meta",
    "write_part",
]

FORMAT = "capsim-dataset/1"
MAX_COUNTS = 65535

_PART = re.compile(r"^(\d{6})-(\d{6})\.npz$")
_LOCATION = re.compile(r"^[a-z][a-z0-9_]*$")
_KEYS = {"readings", "labels", "iteration", "targets", "speeds"}


def _check_location(location: str) -> str:
    if not isinstance(location, str) or not _LOCATION.match(location):
        raise ValueError(f"location must be a lower-case name such as 'upper_arm', got {location!r}")
    return location


def same_free_space(a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether two datasets' free-space counts are the same sensor's. They are computed, not
    chosen: a recomputation that agrees to float rounding (another numpy, another order of
    operations) is the same sensor, so they are compared to 1e-9 relative."""
    return len(a) == len(b) and bool(np.allclose(a, b, rtol=1e-9, atol=0.0))


def write_meta(
    directory: str | Path,
    *,
    locations: Sequence[str],
    iterations: int,
    seed: int,
    sensor: Mapping,
    free_space_counts: Sequence[float],
    config: Mapping,
    window: int = WINDOW,
    sample_rate_hz: float = SAMPLE_RATE_HZ,
) -> dict:
    """Write DIR/meta.json and return it; an existing identical meta is kept (free-space counts equal
    to 1e-9 relative), a different one refused.

    `sensor` holds the sensor's parameters (cover, counts per farad, ...), `free_space_counts` the
    mean reading (6,) of each electrode with no limb near it, `config` the collection's settings
    (no machine paths); all must be JSON-serialisable. The format, package version, label names and units are added.
    """
    locations = [_check_location(name) for name in locations]
    if not locations or len(set(locations)) != len(locations):
        raise ValueError(f"locations must be distinct and non-empty, got {locations}")
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations must be a positive integer, got {iterations}")
    if int(window) != window or window < 1:
        raise ValueError(f"window must be a positive integer, got {window}")
    free = [float(v) for v in np.ravel(free_space_counts)]
    if len(free) != N_CHANNELS or not np.all(np.isfinite(free)):
        raise ValueError(f"free_space_counts needs {N_CHANNELS} finite values, got {free}")
    meta = {
        "format": FORMAT,
        "capsim_version": __version__,
        "locations": locations,
        "iterations": int(iterations),
        "window": int(window),
        "sample_rate_hz": float(sample_rate_hz),
        "n_channels": N_CHANNELS,
        "label_names": list(LABEL_NAMES),
        "label_units": list(LABEL_UNITS),
        "seed": int(seed),
        "sensor": dict(sensor),
        "free_space_counts": free,
        "config": dict(config),
    }
    try:
        meta = json.loads(json.dumps(meta))
    except TypeError as error:
        raise ValueError(f"meta must be JSON-serialisable: {error}") from None
    path = Path(directory) / "meta.json"
    if path.exists():
        old = _read_meta(Path(directory))
        differ = sorted(k for k in set(old) | set(meta) if old.get(k) != meta.get(k))
        if "free_space_counts" in differ and same_free_space(old.get("free_space_counts", []), free):
            differ.remove("free_space_counts")
        if differ:
            raise ValueError(f"{path} exists with other settings ({', '.join(differ)}); use a new folder")
        return old
    fileio.atomic_write_json(path, meta)
    return meta


def stored_ranges(directory: str | Path, location: str) -> list[tuple[int, int]]:
    """Iteration ranges [a, b) of the parts stored for `location`, sorted (names only, not read)."""
    folder = Path(directory) / _check_location(location)
    if not folder.is_dir():
        return []
    ranges = []
    for path in folder.iterdir():
        if path.name.startswith("."):  # an atomic write in progress or abandoned
            continue
        match = _PART.match(path.name)
        if not match:
            raise ValueError(f"unexpected file {path} in a dataset (parts are named 000000-000100.npz)")
        a, b = int(match[1]), int(match[2])
        if b <= a:
            raise ValueError(f"part {path} has an empty iteration range")
        ranges.append((a, b))
    return sorted(ranges)


def write_part(
    directory: str | Path,
    location: str,
    first_iteration: int,
    readings: np.ndarray,
    labels: np.ndarray,
    iteration: np.ndarray,
    targets: np.ndarray,
    speeds: np.ndarray,
) -> Path:
    """Store iterations first_iteration .. first_iteration + len(targets) - 1 of a location's stream.

    Arrays as in the module docstring (readings: integer counts). The part is written atomically;
    a part overlapping a stored one is refused unless it covers exactly the same iterations, in
    which case it replaces it. Returns the file written.
    """
    location = _check_location(location)
    a = int(first_iteration)
    if a != first_iteration or a < 0:
        raise ValueError(f"first_iteration must be a non-negative integer, got {first_iteration}")
    readings, labels, iteration = np.asarray(readings), np.asarray(labels), np.asarray(iteration)
    targets, speeds = np.asarray(targets, dtype=float), np.asarray(speeds, dtype=float)
    b = a + len(targets)
    part = _checked_part(readings, labels, iteration, targets, speeds, a, b, f"part {a}-{b} of {location}")
    for stored in stored_ranges(directory, location):
        if stored != (a, b) and stored[0] < b and a < stored[1]:
            raise ValueError(f"iterations {a}-{b} of {location} overlap the stored part {stored[0]}-{stored[1]}")
    path = Path(directory) / location / f"{a:06d}-{b:06d}.npz"
    fileio.atomic_savez(path, **part)
    return path


def _checked_part(readings, labels, iteration, targets, speeds, a: int, b: int, what: str) -> dict:
    """The part's arrays in their stored dtypes, after checking shapes and values."""
    if b <= a:
        raise ValueError(f"{what}: needs at least one iteration (targets is empty)")
    n = len(readings)
    if readings.shape != (n, N_CHANNELS) or not np.issubdtype(readings.dtype, np.integer):
        raise ValueError(f"{what}: readings must be integer counts of shape (T, {N_CHANNELS}), "
                         f"got {readings.dtype} {readings.shape}")
    if n and (readings.min() < 0 or readings.max() > MAX_COUNTS):
        raise ValueError(f"{what}: readings must lie in 0..{MAX_COUNTS} counts")
    if labels.shape != (n, 4) or iteration.shape != (n,):
        raise ValueError(f"{what}: labels must be (T, 4) and iteration (T,) with T = {n}, "
                         f"got {labels.shape}, {iteration.shape}")
    if targets.shape != (b - a, 4) or speeds.shape != (b - a, 2):
        raise ValueError(f"{what}: targets must be ({b - a}, 4) and speeds ({b - a}, 2), "
                         f"got {targets.shape}, {speeds.shape}")
    if not np.issubdtype(iteration.dtype, np.integer):
        raise ValueError(f"{what}: iteration must be integers, got {iteration.dtype}")
    if n and (iteration[0] < a or iteration[-1] >= b or np.any(np.diff(iteration) < 0)):
        raise ValueError(f"{what}: iteration must be non-decreasing within [{a}, {b})")
    for name, values in (("labels", labels), ("targets", targets), ("speeds", speeds)):
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{what}: {name} must be finite")
    return {
        "readings": readings.astype(np.uint16),
        "labels": labels.astype(np.float64),
        "iteration": iteration.astype(np.int32),
        "targets": targets,
        "speeds": speeds,
    }


@dataclass(frozen=True)
class Stream:
    """One location's continuous stream of samples (arrays as in the module docstring)."""

    location: str
    readings: np.ndarray
    labels: np.ndarray
    iteration: np.ndarray
    targets: np.ndarray
    speeds: np.ndarray


class Windows:
    """A lazy (N, h, 6) array of windows over a (T, 6) array of readings (`readings`, `starts`).

    `windows[i]` is readings[starts[i] : starts[i] + h]: an integer index gives a read-only view,
    a slice or an index array a new array (numpy's fancy indexing on a strided view), and
    `np.asarray(windows)` materialises all of them. `subset(indices)` is again lazy.
    """

    def __init__(self, readings: np.ndarray, starts: np.ndarray, window: int) -> None:
        self.readings = readings
        self._view = np.lib.stride_tricks.sliding_window_view(readings, window, axis=0).transpose(0, 2, 1)
        self.starts = np.asarray(starts, dtype=np.int64)
        self.window = window

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.starts), self.window, self.readings.shape[1])

    @property
    def dtype(self) -> np.dtype:
        return self.readings.dtype

    @property
    def ndim(self) -> int:
        return 3

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, index) -> np.ndarray:
        return self._view[self.starts[index]]

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        if copy is False:
            raise ValueError("windows are built on the fly; they cannot be viewed without a copy")
        out = self._view[self.starts]
        return out if dtype is None else out.astype(dtype, copy=False)

    def subset(self, indices) -> Windows:
        """The windows `indices`, still lazy."""
        return Windows(self.readings, self.starts[indices], self.window)

    def __repr__(self) -> str:
        return f"Windows(shape={self.shape}, dtype={self.dtype})"


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset: windows (N, h, 6) counts, labels (N, 4) SI, and where each window comes from.

    `location` (N,) indexes `meta["locations"]`, `iteration` (N,) is the iteration of the window's
    last sample and `sample` (N,) that sample's index in its location's stream.
    """

    path: Path
    meta: dict
    streams: tuple[Stream, ...]
    windows: Windows
    labels: np.ndarray
    location: np.ndarray
    iteration: np.ndarray
    sample: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def trajectory(self) -> np.ndarray:
        """(N,) id of each window's trajectory, unique per (location, iteration)."""
        return self.location.astype(np.int64) * self.meta["iterations"] + self.iteration

    def summary(self) -> dict:
        """Counts per location and the label ranges (SI), for reports."""
        per_location = {
            s.location: {"iterations": len(s.targets), "samples": len(s.readings),
                         "windows": int(np.sum(self.location == k))}
            for k, s in enumerate(self.streams)
        }
        ranges = {name: [float(self.labels[:, j].min()), float(self.labels[:, j].max())]
                  for j, name in enumerate(LABEL_NAMES)}
        return {"windows": len(self), "locations": per_location, "label_ranges_si": ranges}


def _read_meta(path: Path) -> dict:
    if not path.exists():
        raise FileNotFoundError(f"dataset folder {path} does not exist")
    if not path.is_dir():
        raise ValueError(f"{path} is not a dataset folder")
    meta_path = path / "meta.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{path} has no meta.json: not a capsim dataset (or its collection has not started)")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{meta_path} is not valid JSON: {error}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{meta_path} is not a {FORMAT} meta file")
    expected = {"locations": list, "iterations": int, "window": int, "n_channels": int, "sensor": dict,
                "free_space_counts": list, "sample_rate_hz": float, "seed": int, "config": dict}
    for key, kind in expected.items():
        if not isinstance(meta.get(key), kind):
            raise ValueError(f"{meta_path}: '{key}' is missing or not a {kind.__name__}")
    if meta["n_channels"] != N_CHANNELS or len(meta["free_space_counts"]) != N_CHANNELS:
        raise ValueError(f"{meta_path}: expected {N_CHANNELS} channels, got {meta['n_channels']}")
    if meta["window"] < 1 or meta["iterations"] < 1 or not meta["locations"]:
        raise ValueError(f"{meta_path}: window, iterations and locations must be positive / non-empty")
    for location in meta["locations"]:
        _check_location(location)
    return meta


def _read_part(path: Path, a: int, b: int) -> dict:
    try:
        arrays = fileio.load_arrays(path)
    except (OSError, ValueError) as error:
        raise ValueError(f"corrupt dataset file {path}: {error}") from None
    if set(arrays) != _KEYS:
        raise ValueError(f"corrupt dataset file {path}: expected arrays {sorted(_KEYS)}, found {sorted(arrays)}")
    if arrays["readings"].dtype != np.uint16:
        raise ValueError(f"corrupt dataset file {path}: readings must be uint16, got {arrays['readings'].dtype}")
    return _checked_part(*(arrays[k] for k in ("readings", "labels", "iteration", "targets", "speeds")), a, b,
                         f"corrupt dataset file {path}")


def _spans(ranges: list[tuple[int, int]]) -> str:
    """Stored ranges with touching ones merged, e.g. '0-200, 300-500'."""
    spans: list[list[int]] = []
    for a, b in ranges:
        if spans and spans[-1][1] == a:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    return ", ".join(f"{a}-{b}" for a, b in spans) or "none"


def _read_stream(path: Path, location: str, iterations: int) -> dict:
    ranges = stored_ranges(path, location)
    tiled = (bool(ranges) and ranges[0][0] == 0 and ranges[-1][1] == iterations
             and all(p[1] == q[0] for p, q in zip(ranges, ranges[1:])))
    if not tiled:
        raise ValueError(
            f"dataset {path} is incomplete: {location} has iterations {_spans(ranges)} of 0-{iterations} "
            "stored (resume the collection)"
        )
    parts = [_read_part(path / location / f"{a:06d}-{b:06d}.npz", a, b) for a, b in ranges]
    return {key: np.concatenate([p[key] for p in parts]) for key in _KEYS}


def load(path: str | Path) -> Dataset:
    """Read a dataset folder (see the module docstring); raises ValueError or FileNotFoundError if it
    is missing, incomplete or corrupt."""
    path = Path(path)
    meta = _read_meta(path)
    unknown = sorted(p.name for p in path.iterdir() if p.is_dir() and p.name not in meta["locations"])
    if unknown:
        raise ValueError(f"dataset {path} has folders {unknown} not listed in meta.json")
    h = meta["window"]
    parts = [_read_stream(path, location, meta["iterations"]) for location in meta["locations"]]
    readings = np.concatenate([p["readings"] for p in parts]).astype(np.int64)
    readings.setflags(write=False)  # windows and streams share it
    offsets = np.cumsum([0] + [len(p["readings"]) for p in parts])
    streams = tuple(
        Stream(name, readings[a:b], p["labels"], p["iteration"].astype(np.int64), p["targets"], p["speeds"])
        for name, p, a, b in zip(meta["locations"], parts, offsets[:-1], offsets[1:])
    )
    # A window ends at every local sample t >= h - 1 of a stream; it starts at global row offset + t - h + 1.
    ends = [np.arange(h - 1, len(s.readings)) for s in streams]
    if not sum(map(len, ends)):
        raise ValueError(f"dataset {path} has no windows: every stream is shorter than the window ({h} samples)")
    return Dataset(
        path,
        meta,
        streams,
        Windows(readings, np.concatenate([off + e - h + 1 for off, e in zip(offsets, ends)]), h),
        labels=np.concatenate([s.labels[e] for s, e in zip(streams, ends)]),
        location=np.concatenate([np.full(len(e), k, dtype=np.int64) for k, e in enumerate(ends)]),
        iteration=np.concatenate([s.iteration[e] for s, e in zip(streams, ends)]),
        sample=np.concatenate(ends),
    )
