"""The sensor-fault monitor (capsim.loop.monitor) on synthetic streams, and in trials: faults detected,
the robot backs off, the force stop holds; a fault-free trial trips nothing."""

import math

import numpy as np
import pytest

from capsim.loop.faults import SensorFaults, parse_fault
from capsim.loop.monitor import MonitorConfig, SensorMonitor, stuck_frames

FREE = np.array([464.0, 533.0, 489.0, 599.0, 413.0, 634.0])
NOISE = np.array([0.2, 0.35, 0.5, 0.65, 0.8, 1.0])


def _clean(n=2000, seed=0, approach=True):
    """Noisy counts of a limb coming to ~1 cm (up to +30 counts) and going away again, 100 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    rise = 30.0 * np.sin(np.pi * t / t[-1]) ** 2 if approach else np.zeros(n)
    shape = np.array([0.6, 1.0, 0.6, 0.6, 1.0, 0.6])
    return t, np.rint(FREE + rise[:, None] * shape + rng.standard_normal((n, 6)) * NOISE)


def _run(faults=(), seed=0, training=None):
    t, counts = _clean(seed=seed)
    monitor = SensorMonitor(FREE, NOISE, training)
    counts = SensorFaults([parse_fault(f) for f in faults], seed).apply(t, counts)
    for k in range(0, len(t), 10):
        monitor.frames(t[k:k + 10], counts[k:k + 10])
        monitor.estimate(t[k], np.array([0.0, 0.05, 0.0, 0.0]))
    return monitor.detection


@pytest.mark.parametrize("seed", range(5))
def test_clean_streams_trip_nothing(seed):
    assert _run(seed=seed, training=(FREE + 2, np.full(6, 3.0))) is None


@pytest.mark.parametrize("fault, check, latency", [
    ("dropout:at=5", ("range",), 0.0), ("saturate:at=5", ("range",), 0.0), ("drift-step:at=5", ("rate",), 0.0),
    ("emi:at=5", ("rate", "range"), 1.0), ("stuck:at=5", ("stuck",), 1.5), ("drift-step:at=5,size=200", ("range",), 0.0),
])
def test_each_sensor_fault_is_detected(fault, check, latency):
    detection = _run([fault])
    assert detection is not None and detection.check in check
    assert 5.0 <= detection.time <= 5.0 + latency + 1e-9
    assert fault.startswith("emi") or detection.electrode in (None, 1)


def test_stuck_window_follows_the_noise():
    assert stuck_frames(0.35, 1e-9) == pytest.approx(125, abs=2)  # 1.25 s for the 0.35-count pin
    assert stuck_frames(0.2, 1e-9) > stuck_frames(1.0, 1e-9)
    assert stuck_frames(0.0, 1e-9) == math.inf
    monitor = SensorMonitor(FREE, NOISE)
    assert 1000 < monitor.stuck_frames[0] < math.inf and monitor.stuck_frames[5] == MonitorConfig().min_stuck_frames
    assert SensorMonitor(FREE, np.full(6, 0.1)).stuck_frames[0] == math.inf  # quieter than 30 s allows: unchecked


def test_estimates_leaving_s_and_far_from_training():
    monitor = SensorMonitor(FREE, NOISE)
    for tick in range(2):
        assert monitor.estimate(tick, [0.0, 0.5, 0.0, 0.0]) is None
    assert monitor.estimate(2, [0.0, 0.5, 0.0, 0.0]).check == "estimate"
    assert SensorMonitor(FREE, NOISE).estimate(0, [np.nan, 0, 0, 0]).check == "estimate"
    monitor = SensorMonitor(FREE, NOISE, training=(FREE, np.full(6, 1.0)), config=MonitorConfig(max_training_z=20))
    row = FREE.copy()
    row[3] += 25
    assert monitor.frames([0.0], row[None]).check == "training"


# In trials --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def gown():
    from capsim.sensing.sensor import Sensor

    return Sensor(cover="gown")


def _trial(faults, sensor, scenario="dressing-static"):
    from capsim.learning.estimators import GroundTruth
    from capsim.loop.trial import SCENARIOS, run_trial

    return run_trial(SCENARIOS[scenario], "participant1", 0, GroundTruth(), sensor=sensor, faults=faults)["metrics"]


def test_dropout_in_a_trial_is_detected_and_the_robot_backs_off(gown):
    m = _trial(["dropout:at=0.5"], gown)
    assert m["fault_detected"] and m["detection_check"] == "range"
    assert 0.0 <= m["detection_latency_s"] <= 0.1
    assert m["stop"] == "fault" and not m["success"]
    assert m["fault_action"].startswith("stopped advancing, backed off 5 cm")
    assert any("fault injected: dropout" in e for e in m["events"]) and any("fault detected" in e for e in m["events"])
    assert m["max_force_n"] < 1.0


def test_a_jerk_into_the_tool_stays_under_the_force_limit(gown):
    m = _trial(["jerk:at=0.5"], gown)
    assert m["fault_at_s"] == pytest.approx(0.5, abs=0.011)
    assert m["stop"] == "force" and m["peak_force_n"] <= 10.0 + 1.0


def test_a_fault_free_trial_trips_nothing(gown):
    m = _trial([], gown)
    assert not m["fault_detected"] and m["success"] and m["faults"] == [] and m["fault_action"] == "none"


def test_injection_and_detection_are_logged_in_the_recording(gown, monkeypatch, tmp_path):
    import capsim.loop.record
    from capsim.learning.estimators import GroundTruth
    from capsim.loop.trial import SCENARIOS, run_trial

    messages = []

    class Stub:
        def __init__(self, *args, **kwargs):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def log(self, *args, **kwargs):
            pass

        def message(self, text, level="INFO"):
            messages.append((level, text))

    monkeypatch.setattr(capsim.loop.record, "Recorder", Stub)
    run_trial(SCENARIOS["dressing-static"], "participant1", 0, GroundTruth(), sensor=gown, faults=["stuck:at=0.2"],
              record=tmp_path / "t.rrd")
    texts = [t for _, t in messages]
    assert any(t.startswith("fault injected: stuck") for t in texts)
    assert any(t.startswith("fault detected") and "(stuck)" in t for t in texts)
    assert texts[-1].startswith("stopped: fault")
