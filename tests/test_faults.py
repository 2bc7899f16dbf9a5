"""Fault injection (capsim.loop.faults): parsing, the sensor faults on a stream of counts, the jerk."""

import math

import numpy as np
import pytest

from capsim.loop.faults import (
    FULL_SCALE,
    Fault,
    FaultError,
    Jerk,
    SensorFaults,
    parse_fault,
    parse_faults,
)


def test_parse_defaults_and_parameters():
    f = parse_fault("dropout")
    assert (f.name, f.electrode, f.at, f.duration, f.size) == ("dropout", 1, 5.0, math.inf, 0.0)
    f = parse_fault("dropout:electrode=3,at=2.5,duration=1")
    assert (f.electrode, f.at, f.duration) == (3, 2.5, 1.0)
    assert parse_fault("emi").electrode is None and parse_fault("emi:electrode=2").electrode == 2
    assert parse_fault("drift-step:electrode=all,size=-20").electrode is None
    jerk = parse_fault("jerk:size=0.04,direction=up")
    assert (jerk.size, jerk.duration, jerk.direction) == (0.04, 0.4, "up")
    assert parse_fault(parse_fault("stuck").describe()) == parse_fault("stuck")
    assert parse_faults(None) == () and len(parse_faults(["stuck", "emi"])) == 2


@pytest.mark.parametrize("text", ["", "glitch", "dropout:electrode=6", "dropout:electrode=x", "dropout:at=-1",
                                  "dropout:at=nan", "dropout:foo=1", "dropout:at", "dropout:at=1,at=2",
                                  "jerk:size=2", "jerk:direction=sideways", "emi:rate=0", "stuck:duration=0",
                                  "dropout:at=1e12"])
def test_parse_rejects(text):
    with pytest.raises(FaultError):
        parse_fault(text)


def _stream(faults, n=300, seed=0):
    rng = np.random.default_rng(1)
    counts = 500 + rng.integers(-2, 3, size=(n, 6))
    times = np.arange(n) * 0.01
    injector = SensorFaults([parse_fault(f) for f in faults], seed)
    # in two batches: the state carries across
    out = np.concatenate([injector.apply(times[:137], counts[:137]), injector.apply(times[137:], counts[137:])])
    return times, counts, out, injector


def test_sensor_faults_act_from_their_onset_on_their_channel():
    times, clean, out, injector = _stream(["dropout:electrode=2,at=1", "saturate:electrode=4,at=2,duration=0.5"])
    before = times < 1.0
    np.testing.assert_array_equal(out[before], clean[before])
    assert np.all(out[~before, 2] == 0)
    sat = (times >= 2.0) & (times < 2.5)
    assert np.all(out[sat, 4] == FULL_SCALE) and np.all(out[~sat, 4] == clean[~sat, 4])
    np.testing.assert_array_equal(out[:, [0, 1, 3, 5]], clean[:, [0, 1, 3, 5]])
    assert injector.onsets == {0: 1.0, 1: 2.0}


def test_stuck_repeats_the_last_clean_reading_and_drift_step_adds():
    times, clean, out, _ = _stream(["stuck:electrode=1,at=1", "drift-step:electrode=0,at=0.5,size=30"])
    k = int(np.searchsorted(times, 1.0))
    assert np.all(out[k:, 1] == clean[k - 1, 1])
    k = int(np.searchsorted(times, 0.5))
    np.testing.assert_array_equal(out[k:, 0], clean[k:, 0] + 30)


def test_emi_is_seeded_common_and_bursty():
    _, clean, a, _ = _stream(["emi:at=0,rate=10"])
    _, _, b, _ = _stream(["emi:at=0,rate=10"])
    _, _, c, _ = _stream(["emi:at=0,rate=10"], seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    hit = np.any(a != clean, axis=1)
    assert 0.05 < hit.mean() < 0.9  # bursts, not a constant offset
    d = (a - clean)[hit]
    assert np.all(d.max(axis=1) - d.min(axis=1) <= 1)  # the same source on every channel (clipping aside)


def test_jerk_displacement():
    jerk = Jerk(parse_fault("jerk:size=0.06,duration=0.2"), onset=1.0)
    assert np.all(jerk.offset(2.0) == 0)  # not aimed yet
    pose = np.eye(4)
    pose[:3, 3] = [0, 0, 0.1]
    jerk.aim(np.zeros(3), pose)
    np.testing.assert_allclose(jerk.offset(0.5), 0)
    np.testing.assert_allclose(jerk.offset(1.1), [0, 0, 0.03], atol=1e-12)
    np.testing.assert_allclose(jerk.offset(5.0), [0, 0, 0.06])
    speeds = np.diff([jerk.offset(t)[2] for t in np.linspace(1.0, 1.2, 2001)]) / 1e-4
    assert speeds.max() == pytest.approx(1.875 * 0.06 / 0.2, rel=1e-3)
    away = Jerk(parse_fault("jerk:direction=away"))
    away.aim(np.zeros(3), pose)
    np.testing.assert_allclose(away.direction, [0, 0, -1])


def test_fault_dataclass_validates():
    with pytest.raises(FaultError):
        Fault("dropout", electrode=True)
    assert Fault("stuck").sensor and not Fault("jerk").sensor
