"""Tests of capsim.learning.dataset: writing streams, loading them as windows, refusing bad data."""

import json
import math
import pickle

import numpy as np
import pytest

from capsim.constants import WINDOW
from capsim.learning import dataset
from capsim.learning.dataset import load, stored_ranges, write_meta, write_part

FREE_SPACE = 500.0
ELECTRODE_X = np.tile([-0.0425, 0.0, 0.0425], 2)
ELECTRODE_Y = np.repeat([0.0275, -0.0275], 3)
LOW = np.array([-0.10, 0.0, -math.pi / 8, -math.pi / 8])
HIGH = np.array([0.10, 0.15, math.pi / 8, math.pi / 8])


def synthetic_readings(labels: np.ndarray, rng: np.random.Generator, noise: float = 0.5) -> np.ndarray:
    """Counts (T, 6) that fall off smoothly with each electrode's gap to a limb at `labels`, plus noise."""
    p_y, p_z, theta_y, theta_z = (labels[:, [j]] for j in range(4))
    gap = p_z + ELECTRODE_X * np.tan(theta_y) + 0.01
    lateral = ELECTRODE_Y * np.cos(theta_z) + ELECTRODE_X * np.sin(theta_z) - p_y
    signal = 60.0 * 0.02 / (gap + 0.02) * np.exp(-((lateral / 0.06) ** 2))
    return np.rint(FREE_SPACE + signal + noise * rng.standard_normal(signal.shape)).astype(np.int64)


def synthetic_iterations(rng: np.random.Generator, start: np.ndarray, n: int):
    """n iterations of Algorithm 1 with fast moves: (labels, iteration, targets, speeds), continuing from `start`."""
    labels, iteration, targets, speeds = [], [], [], []
    current = start
    for i in range(n):
        target = rng.uniform(LOW, HIGH)
        speed = np.array([rng.uniform(0.12, 0.4), rng.uniform(math.pi / 5, math.pi / 2)])
        duration = max(np.linalg.norm((target - current)[:2]) / speed[0], np.abs(target - current)[2:].max() / speed[1])
        steps = max(int(math.ceil(duration * 100)), 1)
        fraction = np.arange(1, steps + 1)[:, None] / steps
        labels.append(current + fraction * (target - current))
        iteration.append(np.full(steps, i))
        targets.append(target)
        speeds.append(speed)
        current = target
    return np.concatenate(labels), np.concatenate(iteration), np.array(targets), np.array(speeds)


def write_synthetic(directory, locations=("wrist", "shin"), iterations=12, seed=0, chunk=None, cover="gown"):
    """A complete synthetic dataset; each location written in parts of `chunk` iterations (default whole)."""
    write_meta(directory, locations=locations, iterations=iterations, seed=seed,
               sensor={"cover": cover, "counts_per_farad": 5e13}, free_space_counts=[FREE_SPACE] * 6,
               config={"source": "synthetic"})
    rng = np.random.default_rng(seed)
    for location in locations:
        labels, iteration, targets, speeds = synthetic_iterations(rng, np.zeros(4), iterations)
        readings = synthetic_readings(labels, rng)
        step = chunk or iterations
        for a in range(0, iterations, step):
            rows = (iteration >= a) & (iteration < a + step)
            write_part(directory, location, a, readings[rows], labels[rows], iteration[rows],
                       targets[a:a + step], speeds[a:a + step])
    return directory


@pytest.fixture
def data_dir(tmp_path):
    return write_synthetic(tmp_path / "data", chunk=5)


def test_shapes_and_meta(data_dir):
    data = load(data_dir)
    n = sum(len(s.readings) - WINDOW + 1 for s in data.streams)
    assert data.windows.shape == (n, WINDOW, 6) and len(data.windows) == n == len(data)
    assert data.labels.shape == (n, 4) and data.iteration.shape == data.location.shape == data.sample.shape == (n,)
    assert data.meta["window"] == WINDOW and data.meta["locations"] == ["wrist", "shin"]
    assert data.meta["sensor"]["cover"] == "gown" and data.meta["format"] == dataset.FORMAT
    assert [len(s.targets) for s in data.streams] == [12, 12]
    summary = data.summary()
    assert summary["windows"] == n and sum(v["windows"] for v in summary["locations"].values()) == n


def test_each_window_ends_at_its_label_sample(data_dir):
    data = load(data_dir)
    for n in np.random.default_rng(1).choice(len(data), 200, replace=False):
        stream = data.streams[data.location[n]]
        t = data.sample[n]
        assert t >= WINDOW - 1
        np.testing.assert_array_equal(data.windows[n], stream.readings[t - WINDOW + 1:t + 1])
        np.testing.assert_array_equal(data.labels[n], stream.labels[t])
        assert data.iteration[n] == stream.iteration[t]
    # Windows start at the first full window of every location and never span two locations.
    firsts = np.flatnonzero(np.diff(data.location, prepend=-1))
    np.testing.assert_array_equal(data.sample[firsts], WINDOW - 1)


def test_parts_form_one_continuous_stream(tmp_path):
    whole, parts = load(write_synthetic(tmp_path / "a")), load(write_synthetic(tmp_path / "b", chunk=5))
    assert stored_ranges(tmp_path / "b", "wrist") == [(0, 5), (5, 10), (10, 12)]
    np.testing.assert_array_equal(np.asarray(whole.windows), np.asarray(parts.windows))
    np.testing.assert_array_equal(whole.labels, parts.labels)
    np.testing.assert_array_equal(whole.trajectory, parts.trajectory)


def test_lazy_indexing_matches_materialised(data_dir):
    windows = load(data_dir).windows
    full = np.asarray(windows)
    assert full.shape == windows.shape and full.dtype == windows.dtype == np.int64
    index = np.array([5, 0, len(windows) - 1, 5])
    np.testing.assert_array_equal(windows[index], full[index])
    np.testing.assert_array_equal(windows[10:20], full[10:20])
    np.testing.assert_array_equal(windows[-1], full[-1])
    subset = windows.subset(index)
    assert len(subset) == 4 and subset.shape == (4, WINDOW, 6)
    np.testing.assert_array_equal(np.asarray(subset, dtype=np.float32), full[index].astype(np.float32))
    with pytest.raises(ValueError):
        windows[0][0, 0] = 1  # a view of the stored stream is read-only


def test_trajectories_are_location_iteration_pairs(data_dir):
    data = load(data_dir)
    pairs = set(zip(data.location.tolist(), data.iteration.tolist()))
    assert len(np.unique(data.trajectory)) == len(pairs)


def test_overlapping_parts_are_refused_and_identical_ones_replaced(data_dir):
    stream = load(data_dir).streams[0]
    rows = stream.iteration < 5
    args = (stream.readings[rows], stream.labels[rows], stream.iteration[rows], stream.targets[:5], stream.speeds[:5])
    write_part(data_dir, "wrist", 0, *args)  # the same iterations again: replaced, not duplicated
    assert stored_ranges(data_dir, "wrist") == [(0, 5), (5, 10), (10, 12)]
    with pytest.raises(ValueError, match="overlap"):
        write_part(data_dir, "wrist", 3, args[0], args[1], args[2] + 3, *args[3:])


def test_part_arguments_are_checked(tmp_path):
    ok = dict(readings=np.zeros((10, 6), int), labels=np.zeros((10, 4)), iteration=np.zeros(10, int),
              targets=np.zeros((1, 4)), speeds=np.zeros((1, 2)))
    bad = [
        dict(readings=np.zeros((10, 5), int)),
        dict(readings=np.zeros((10, 6))),  # not integer counts
        dict(readings=np.full((10, 6), 70000)),
        dict(labels=np.full((10, 4), np.nan)),
        dict(iteration=np.ones(10, int)),  # outside [0, 1)
        dict(targets=np.zeros((0, 4)), speeds=np.zeros((0, 2))),
    ]
    for change in bad:
        with pytest.raises(ValueError):
            write_part(tmp_path, "wrist", 0, **{**ok, **change})
    with pytest.raises(ValueError, match="location"):
        write_part(tmp_path, "Wrist/..", 0, **ok)


def test_meta_is_kept_or_refused_on_resume(tmp_path):
    kwargs = dict(locations=["wrist"], iterations=3, seed=1, sensor={"cover": "gown"}, free_space_counts=[1.0] * 6,
                  config={"speed": [0.03, 0.1]})
    first = write_meta(tmp_path, **kwargs)
    assert write_meta(tmp_path, **kwargs) == first
    with pytest.raises(ValueError, match="seed"):
        write_meta(tmp_path, **{**kwargs, "seed": 2})
    # Free-space counts recomputed to float rounding are the same sensor; a real change is not.
    assert write_meta(tmp_path, **{**kwargs, "free_space_counts": [1.0 + 1e-13] * 6}) == first
    with pytest.raises(ValueError, match="free_space_counts"):
        write_meta(tmp_path, **{**kwargs, "free_space_counts": [1.001] * 6})
    with pytest.raises(ValueError, match="JSON"):
        write_meta(tmp_path / "other", **{**kwargs, "config": {"x": object()}})


def test_missing_and_incomplete_datasets(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="meta.json"):
        load(tmp_path)
    directory = write_synthetic(tmp_path / "data", chunk=5)
    (directory / "wrist" / "000005-000010.npz").unlink()
    with pytest.raises(ValueError, match=r"incomplete: wrist has iterations 0-5, 10-12 of 0-12"):
        load(directory)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_arrays", "bad_meta", "random_middle", "pickle",
                                    "objects"])
def test_corrupt_files_are_reported(data_dir, damage):
    part = data_dir / "shin" / "000005-000010.npz"
    if damage == "truncate":
        part.write_bytes(part.read_bytes()[:1000])
    elif damage == "garbage":
        part.write_bytes(b"not a zip file at all")
    elif damage == "wrong_arrays":
        np.savez(part, readings=np.zeros((3, 6), np.uint16))
    elif damage == "random_middle":
        raw = bytearray(part.read_bytes())
        middle = len(raw) // 2
        raw[middle:middle + 256] = np.random.default_rng(0).integers(0, 256, 256, dtype=np.uint8).tobytes()
        part.write_bytes(bytes(raw))
    elif damage == "pickle":
        part.write_bytes(pickle.dumps({"readings": np.zeros((3, 6), np.uint16)}))
    elif damage == "objects":
        with np.load(part, allow_pickle=False) as stored:
            arrays = dict(stored)
        np.savez(part, **{**arrays, "labels": np.array([None] * len(arrays["labels"]), dtype=object)})
    else:
        (data_dir / "meta.json").write_text(json.dumps({"format": dataset.FORMAT, "window": "fifty"}))
    with pytest.raises(ValueError, match="meta.json" if damage == "bad_meta" else "corrupt dataset file .*shin") as error:
        load(data_dir)
    assert "\n" not in str(error.value) and "allow_pickle" not in str(error.value)
    if damage in ("pickle", "objects"):
        assert "pickled Python objects, refused unread" in str(error.value)


def test_inconsistent_shapes_are_reported(data_dir):
    part = data_dir / "wrist" / "000000-000005.npz"
    with np.load(part, allow_pickle=False) as stored:
        arrays = dict(stored)
    arrays["labels"] = arrays["labels"][:-1]
    np.savez(part, **arrays)
    with pytest.raises(ValueError, match="corrupt dataset file .*labels must be"):
        load(data_dir)
