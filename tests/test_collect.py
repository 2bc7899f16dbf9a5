"""Tests of capsim.collect: Algorithm 1's invariants, determinism, resume and bad input.

The collections here are tiny (a few iterations at two locations) and use a stand-in sensor, a
smooth function of each electrode's distance to the limb, so they test the collection, not the
sensor model.
"""

import dataclasses
import os
import signal
import subprocess
import sys
import time
from importlib import resources

import numpy as np
import pytest

from capsim import collect, constants
from capsim.constants import TARGET_HIGH, TARGET_LOW
from capsim.errors import ConfigurationError
from capsim.learning import collection, dataset
from capsim.learning.collection import (
    LIFT_CLEARANCE,
    ROTATION_SPEED,
    TRANSLATION_SPEED,
    CommandPath,
    Site,
    draw_iteration,
)
from capsim.learning.recording import Args
from capsim.learning.recording import collect as run_collection
from capsim.sensing import limb_samples
from capsim.sensing.layout import electrode_centers, plate_clearance
from capsim.sensing.readout import ReadoutConfig, Teensy
from capsim.world import human, traversal
from capsim.world import scene as scenes

LOCATIONS = ("forearm", "ankle")
TINY = dict(iterations=3, seed=7, locations=LOCATIONS, chunk=2)


@dataclasses.dataclass(frozen=True)
class StandIn:
    """Capacitance (F) of each electrode: 10 pF + 0.5 pF exp(-gap / 2 cm), gap from its centre to the limb."""

    cover: str = "gown"

    def capacitance(self, capsules: np.ndarray) -> np.ndarray:
        capsules = np.asarray(capsules, dtype=float)
        if capsules.shape[-2] == 0:
            return np.full((*capsules.shape[:-2], 6), 10e-12)
        centres = electrode_centers()
        start, axis = capsules[..., None, :, :3], capsules[..., None, :, 3:6] - capsules[..., None, :, :3]
        offset = centres[:, None, :] - start
        t = np.clip(np.sum(offset * axis, -1) / np.sum(axis * axis, -1), 0.0, 1.0)
        gap = (np.linalg.norm(offset - t[..., None] * axis, axis=-1) - capsules[..., None, :, 6]).min(-1)
        return 10e-12 + 0.5e-12 * np.exp(-np.maximum(gap, 0.0) / 0.02)


class Interrupting(StandIn):
    """The stand-in, interrupted (as by Ctrl-C) when `calls` readings of batches of samples have begun."""

    calls = 0

    def capacitance(self, capsules: np.ndarray) -> np.ndarray:
        if np.asarray(capsules).ndim == 3:
            type(self).calls -= 1
            if type(self).calls == 0:
                raise KeyboardInterrupt
        return super().capacitance(capsules)


def _arrays(path) -> dict:
    data = dataset.load(path)
    return {(s.location, key): getattr(s, key) for s in data.streams
            for key in ("readings", "labels", "iteration", "targets", "speeds")}


def _assert_same(a, b) -> None:
    arrays_a, arrays_b = _arrays(a), _arrays(b)
    assert arrays_a.keys() == arrays_b.keys()
    for key in arrays_a:
        np.testing.assert_array_equal(arrays_a[key], arrays_b[key], err_msg=str(key))
    for location in LOCATIONS:
        assert collection.stats_path(a, location).read_text() == collection.stats_path(b, location).read_text()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "data"
    summary = run_collection(Args(out=out, workers=1, **TINY), sensor=StandIn(), progress=False)
    return out, summary


def _site(location: str) -> Site:
    limb = "arm" if location in traversal.LIMB_LOCATIONS["arm"] else "leg"
    scene = scenes.build_scene("training", collection.POSTURES[limb], cover="none")
    capsules = scene.limb_capsules_world()
    return Site(location, traversal.location_pose(capsules, location, 0.0), capsules)


def test_plate_clearance_is_the_gap_to_the_electrode_face():
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, capsules = limb_samples.sample_limb(rng, limb_samples.TRAINING_RANGES)
        assert plate_clearance(capsules).min() == pytest.approx(limb_samples.plate_gap(capsules), abs=1e-9)
    through = np.array([[-0.2, 0.0, 0.0, 0.2, 0.0, 0.0, 0.01]])
    assert plate_clearance(through)[0] == pytest.approx(-0.01)
    beside = np.array([[0.1, 0.0, -0.5, 0.1, 0.0, 0.5, 0.01]])  # vertical, past the plate's edge
    assert plate_clearance(beside)[0] == pytest.approx(0.1 - 0.0575 - 0.01)


def test_lift_raises_only_what_comes_too_close():
    site = _site("forearm")
    clear = np.array([0.0, 0.05, 0.2, -0.1])
    np.testing.assert_array_equal(site.lift(clear), clear)
    for y in ([0.0, 0.0, 0.0, 0.0], [0.02, 0.001, -0.39, 0.3], [0.05, 0.0, 0.3, 0.2]):
        lifted = site.lift(np.array(y))
        np.testing.assert_array_equal(np.delete(lifted, 1), np.delete(y, 1))
        assert lifted[1] > y[1]
        assert LIFT_CLEARANCE <= site.clearance(lifted) < LIFT_CLEARANCE + 1e-6
    # Over a straight capsule, the pose of y has the label y.
    y = np.array([0.03, 0.04, 0.2, -0.3])
    np.testing.assert_allclose(human.sensor_label(site.sensor_pose(y), site.capsules[1:2]), y, atol=1e-12)


def test_command_path_moves_each_part_at_its_speed():
    start = np.zeros(4)
    targets = np.array([[0.06, 0.08, 0.0, 0.0], [0.06, 0.08, 0.3, 0.4]])
    speeds = np.array([[0.05, 0.1], [0.05, 0.25]])
    path = CommandPath(start, targets, speeds)
    np.testing.assert_allclose(path.ends, [0.0, 2.0, 4.0])  # 0.1 m at 5 cm/s, then 0.5 rad at 0.25 rad/s
    np.testing.assert_allclose(path.at(1.0), [0.03, 0.04, 0.0, 0.0])
    np.testing.assert_allclose(path.at(np.array([0.0, 2.0, 3.0, 9.0])), [start, targets[0], [0.06, 0.08, 0.15, 0.2],
                                                                         targets[1]])
    np.testing.assert_array_equal(path.iteration(np.array([0.0, 0.01, 2.0, 2.01, 4.0, 5.0])), [0, 0, 0, 1, 1, 1])
    slow_rotation = CommandPath(start, targets[1:], np.array([[0.1, 0.1]]))
    np.testing.assert_allclose(slow_rotation.ends, [0.0, 5.0])  # rotation (0.5 rad) takes longer than 1 s
    np.testing.assert_allclose(slow_rotation.at(2.0), [0.06, 0.08, 0.12, 0.16])  # translation has arrived


def test_targets_and_speeds_follow_algorithm_1(tiny):
    out, summary = tiny
    data = dataset.load(out)
    assert data.meta["locations"] == list(LOCATIONS) and data.meta["iterations"] == 3 and data.meta["seed"] == 7
    np.testing.assert_allclose(data.meta["free_space_counts"], [10e-12 * ReadoutConfig().counts_per_farad] * 6)
    assert data.meta["config"]["person"] == "training" and data.meta["sensor"]["readout"]["counts_per_farad"] == 5e13
    for stream in data.streams:
        site = _site(stream.location)
        for i, (target, speeds) in enumerate(zip(stream.targets, stream.speeds)):
            drawn, drawn_speeds = draw_iteration(7, stream.location, i)
            np.testing.assert_array_equal(speeds, drawn_speeds)
            assert TRANSLATION_SPEED[0] <= speeds[0] <= TRANSLATION_SPEED[1]
            assert ROTATION_SPEED[0] <= speeds[1] <= ROTATION_SPEED[1]
            assert np.all(TARGET_LOW <= target) and np.all(target <= TARGET_HIGH)
        drawn = np.array([draw_iteration(7, stream.location, i)[0] for i in range(3)])
        np.testing.assert_array_equal(stream.targets, site.lift(drawn))  # drawn in S, lifted where too close
        assert summary["locations"][stream.location]["iterations"] == 3
    assert summary["windows"] == len(data)


def test_windows_end_at_the_sample_of_their_label(tiny):
    out, _ = tiny
    data = dataset.load(out)
    for k in np.random.default_rng(0).choice(len(data), 50, replace=False):
        stream = data.streams[data.location[k]]
        t = data.sample[k]
        np.testing.assert_array_equal(data.windows[k], stream.readings[t - constants.WINDOW + 1 : t + 1])
        np.testing.assert_array_equal(data.labels[k], stream.labels[t])
        assert data.iteration[k] == stream.iteration[t]
    for stream in data.streams:  # sample j, at (j + 1) / 100 s, belongs to the command segment holding that time
        site = _site(stream.location)
        path = CommandPath(site.lift(np.zeros(4)), stream.targets, stream.speeds)
        times = np.arange(1, len(stream.labels) + 1) / 100.0
        np.testing.assert_array_equal(stream.iteration, path.iteration(times))
        assert times[-1] <= path.duration < times[-1] + 0.01


def test_labels_come_from_the_lagging_robot(tiny):
    out, summary = tiny
    for stream in dataset.load(out).streams:
        site = _site(stream.location)
        path = CommandPath(site.lift(np.zeros(4)), stream.targets, stream.speeds)
        command = site.lift(path.at(np.arange(1, len(stream.labels) + 1) / 100.0))
        lag = np.abs(stream.labels - command)
        assert 1e-4 < lag[:, 0].mean() < 0.02 and 1e-4 < lag[:, 1].mean() < 0.02  # metres
        assert 1e-3 < lag[:, 2:].mean() < 0.1  # radians
        # The label follows the command some samples later, not at once.
        delay = [np.abs(stream.labels[s:] - command[: len(command) - s]).mean() for s in range(0, 30, 5)]
        assert min(delay[1:]) < delay[0]
        stats = summary["locations"][stream.location]
        assert 0.0 < stats["tracking"]["position_error_m"]["mean"] < 0.03
    assert summary["locations"]["ankle"]["lift"]["start_p_z_m"] > LIFT_CLEARANCE  # the foot rises beside the ankle


def test_the_same_seed_gives_the_same_data_whatever_the_workers(tiny, tmp_path):
    out, _ = tiny
    run_collection(Args(out=tmp_path / "two", workers=2, **TINY), sensor=StandIn(), progress=False)
    _assert_same(out, tmp_path / "two")


def test_an_interrupted_collection_resumes_without_loss_or_duplicates(tiny, tmp_path):
    out, _ = tiny
    args = Args(out=tmp_path / "resumed", workers=1, **TINY)
    Interrupting.calls = 3  # the forearm's first chunk takes two batches; the third is in its second chunk
    with pytest.raises(KeyboardInterrupt):
        run_collection(args, sensor=Interrupting(), progress=False)
    assert dataset.stored_ranges(args.out, "forearm") == [(0, 2)] and not dataset.stored_ranges(args.out, "ankle")
    first = args.out / "forearm" / "000000-000002.npz"
    written = first.stat().st_mtime_ns
    summary = run_collection(args, sensor=StandIn(), progress=False)
    assert first.stat().st_mtime_ns == written  # kept, not written again
    assert summary["collected_iterations"] == 4
    _assert_same(out, args.out)
    assert run_collection(args, sensor=StandIn(), progress=False)["collected_iterations"] == 0


@pytest.mark.skipif(not (resources.files("capsim") / "data" / "fastpath_bare.npz").is_file(),
                    reason="needs the fitted sensor fast path (python -m capsim.fastpath_fit)")
def test_a_killed_command_resumes_to_the_same_data(tmp_path):
    command = [sys.executable, "-m", "capsim.collect", "--iterations", "4", "--chunk", "1", "--seed", "3",
               "--locations", "forearm"]
    killed = subprocess.Popen([*command, "--out", str(tmp_path / "killed")], stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not dataset.stored_ranges(tmp_path / "killed", "forearm") and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(killed.pid, signal.SIGKILL)
    finally:
        killed.wait()
    assert 1 <= len(dataset.stored_ranges(tmp_path / "killed", "forearm")) < 4
    for out in ("killed", "whole"):
        result = subprocess.run([*command, "--out", str(tmp_path / out)], capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
    assert dataset.stored_ranges(tmp_path / "killed", "forearm") == [(0, 1), (1, 2), (2, 3), (3, 4)]
    killed, whole = dataset.load(tmp_path / "killed"), dataset.load(tmp_path / "whole")
    assert killed.meta == whole.meta
    for key in ("readings", "labels", "iteration", "targets", "speeds"):
        np.testing.assert_array_equal(getattr(killed.streams[0], key), getattr(whole.streams[0], key))
    other = subprocess.run([*command, "--out", str(tmp_path / "whole"), "--seed", "4"],
                           capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and other.stderr.count("\n") == 1 and "other settings" in other.stderr


def test_a_folder_of_another_configuration_is_refused(tiny):
    out, _ = tiny
    with pytest.raises(ConfigurationError, match="other settings"):
        run_collection(Args(out=out, **{**TINY, "seed": 8}), sensor=StandIn(), progress=False)
    (out / "forearm" / "000001-000002.npz").write_bytes(b"")
    try:
        with pytest.raises(ConfigurationError, match="did not write"):
            run_collection(Args(out=out, **TINY), sensor=StandIn(), progress=False)
    finally:
        (out / "forearm" / "000001-000002.npz").unlink()


def test_readout_draws_do_not_depend_on_the_capacitance():
    """Resuming advances the readout over stored frames with zeros; its noise must not depend on them."""
    x = np.full((40, 6), 12e-12)
    a, b = Teensy(ReadoutConfig(emi_rate_hz=5.0), 3), Teensy(ReadoutConfig(emi_rate_hz=5.0), 3)
    a.read_batch(np.zeros((100, 6)))
    b.read_batch(np.random.default_rng(0).uniform(5e-12, 20e-12, (100, 6)))
    np.testing.assert_array_equal(a.read_batch(x), b.read_batch(x))


@pytest.mark.parametrize("argv, message", [
    (["--locations", "forearm,elbow"], "--locations"),
    (["--cover", "velvet"], "invalid choice"),
    (["--iterations", "0"], "--iterations"),
    (["--person", "nobody"], "unknown person"),
    (["--workers", "two"], "--workers"),
])
def test_bad_input_is_one_line_and_status_2(tmp_path, capsys, argv, message):
    assert collect.main(["--out", str(tmp_path / "data"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "data").exists()


def test_the_module_runs_as_a_command(tmp_path):
    result = subprocess.run([sys.executable, "-m", "capsim.collect", "--out", str(tmp_path), "--iterations", "0"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr


def test_clamped_clears_a_limb_pressing_on_the_plate_edge():
    from capsim.learning.collection import SENSOR_CLEARANCE, clamped
    from capsim.sensing.layout import plate_clearance

    beside_edge = [[0.09, -0.2, -0.001, 0.09, 0.2, -0.001, 0.04]]  # cuts the plate's +x edge
    clear = [[-0.2, 0.0, -0.05, 0.2, 0.0, -0.05, 0.04]]
    capsules = np.array([beside_edge, clear])
    out = clamped(capsules)
    after = plate_clearance(out).min(axis=1)
    assert after[0] == pytest.approx(SENSOR_CLEARANCE, abs=1e-9)  # the smallest shift that clears it
    assert np.array_equal(out[1], capsules[1])  # a clear sample is left alone
    assert np.allclose(out[..., [0, 1, 3, 4, 6]], capsules[..., [0, 1, 3, 4, 6]])  # moved along -z only


def test_a_damaged_fast_path_is_one_line_and_status_2(tmp_path, monkeypatch, capsys):
    from capsim import resources as package_files
    from capsim.sensing.fastpath import surrogate

    damaged = tmp_path / "fastpath_bare.npz"
    damaged.write_bytes(surrogate.surrogate_path("bare").read_bytes()[:50_000])
    monkeypatch.setattr(package_files, "fastpath_file", lambda geometry: damaged)
    surrogate.shipped_surrogate.cache_clear()
    try:
        assert collect.main(["--out", str(tmp_path / "data"), "--iterations", "2"]) == 2
    finally:
        surrogate.shipped_surrogate.cache_clear()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{damaged} is not a readable fast-path file" in err and "fastpath_fit" in err
    assert not (tmp_path / "data").exists()
