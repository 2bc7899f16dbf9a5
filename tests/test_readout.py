import dataclasses
import math

import numpy as np
import pytest

from capsim.sensing.readout import ReadoutConfig, Teensy, counts_to_capacitance

PF = 1e-12


def frames(n: int, picofarads: float = 10.0) -> np.ndarray:
    return np.full((n, 6), picofarads * PF)


def only(**fields) -> ReadoutConfig:
    """The ideal readout with the given fields switched on."""
    return dataclasses.replace(ReadoutConfig.ideal(), **fields)


def test_one_picofarad_is_fifty_counts():
    counts = Teensy(ReadoutConfig.ideal(), seed=0).read(np.full(6, PF))
    assert counts.dtype == np.int64
    assert counts.shape == (6,)
    np.testing.assert_array_equal(counts, 50)


def test_ideal_counts_are_rounded_gain():
    c = np.array([[0.0, 6.0, 8.14, 10.0, 12.0, 1.26]]) * PF
    counts = Teensy(ReadoutConfig.ideal(), seed=0).read_batch(c)
    np.testing.assert_array_equal(counts, [[0, 300, 407, 500, 600, 63]])
    assert np.all(np.abs(counts_to_capacitance(counts, ReadoutConfig.ideal()) - c) < 0.01 * PF)  # half a count


def test_saturates_at_16_bits_and_at_zero():
    high = Teensy(ReadoutConfig.ideal(), seed=0).read(np.full(6, 2000 * PF))
    np.testing.assert_array_equal(high, 65535)
    low = Teensy(only(drift_std_counts=1000.0), seed=0).read_batch(frames(200, 0.0))
    assert low.min() == 0 and (low == 0).mean() > 0.2 and low.max() > 0


def test_default_noise_levels_match_the_paper():
    assert min(ReadoutConfig().noise_std_counts) >= 0.2
    assert max(ReadoutConfig().noise_std_counts) <= 1.0
    assert max(ReadoutConfig.noisy().noise_std_counts) == 8.5


def test_noise_std_per_pin():
    sigma = np.array([0.5, 1.0, 2.0, 4.0, 6.0, 8.5])
    n = 20000
    counts = Teensy(only(noise_std_counts=tuple(sigma)), seed=1).read_batch(frames(n))
    expected = np.sqrt(sigma**2 + 1 / 12)  # Sheppard's correction for rounding to integers
    np.testing.assert_allclose(counts.std(axis=0), expected, rtol=0.05)
    assert np.all(np.abs(counts.mean(axis=0) - 500) < 5 * sigma / math.sqrt(n))


def test_drift_is_an_ornstein_uhlenbeck_process():
    std, tau = 100.0, 10.0
    config = only(drift_std_counts=std, drift_time_constant_s=tau)
    counts = Teensy(config, seed=2).read_batch(frames(100_000))
    drift = counts - 500.0
    np.testing.assert_allclose(drift.std(axis=0), std, rtol=0.25)
    lag1 = [np.corrcoef(d[:-1], d[1:])[0, 1] for d in drift.T]
    np.testing.assert_allclose(lag1, math.exp(-0.01 / tau), atol=2e-3)


def test_drift_is_slow_at_the_default_time_constant():
    config = only(drift_std_counts=100.0, drift_time_constant_s=ReadoutConfig().drift_time_constant_s)
    counts = Teensy(config, seed=3).read_batch(frames(60_000))  # ten minutes
    step = np.diff(counts, axis=0).std(axis=0)
    excursion = np.ptp(counts, axis=0)
    assert np.all(step < 0.05 * excursion)


def test_default_drifts_are_a_tenth_of_a_count_per_pin_and_a_tenth_of_a_percent_in_common():
    assert ReadoutConfig().drift_std_counts == 0.1 and ReadoutConfig().gain_drift_std == 1e-3
    # On a 500-count pin the common drift is half a count; both together stay under a count.
    config = only(drift_std_counts=ReadoutConfig().drift_std_counts, gain_drift_std=ReadoutConfig().gain_drift_std)
    counts = np.stack([Teensy(config, seed=s).read_batch(frames(1, 10.0))[0] for s in range(1000)])
    assert 0.4 < (counts - 500).std() < 0.75


def test_gain_drift_is_common_to_the_pins_and_proportional_to_each_reading():
    config = only(gain_drift_std=0.01)
    c = np.array([[2.0, 4.0, 6.0, 8.0, 10.0, 12.0]]) * PF  # 100 ... 600 counts
    offsets = np.stack([Teensy(config, seed=s).read_batch(c)[0] for s in range(400)]) - c * 5e13
    np.testing.assert_allclose(offsets.std(axis=0), 0.01 * c[0] * 5e13, rtol=0.15)
    # One draw per frame shared by all pins: the relative offsets are the same on every pin.
    relative = offsets / (c * 5e13)
    assert np.abs(relative - relative.mean(axis=1, keepdims=True)).max() < 0.5 / 100 + 1e-9


def test_a_readout_without_gain_drift_reads_as_before_the_gain_drift_existed():
    # The pins' own drift draws from its own stream, unchanged by the common gain drift's.
    pins = only(drift_std_counts=5.0)
    both = only(drift_std_counts=5.0, gain_drift_std=0.01)
    c = np.zeros((300, 6))
    np.testing.assert_array_equal(Teensy(pins, seed=4).read_batch(c), Teensy(both, seed=4).read_batch(c))


def test_redraw_drift_starts_a_fresh_stationary_state():
    config = only(drift_std_counts=50.0, gain_drift_std=0.05)
    teensy = Teensy(config, seed=5)
    c = frames(1, 10.0)
    states = []
    for _ in range(400):
        teensy.redraw_drift()
        states.append(teensy.read_batch(c)[0] - 500.0)
    states = np.array(states)
    expected = math.hypot(50.0, 0.05 * 500)
    np.testing.assert_allclose(states.std(axis=0), expected, rtol=0.15)
    lag1 = np.mean([np.corrcoef(d[:-1], d[1:])[0, 1] for d in states.T])
    assert abs(lag1) < 0.15  # independent draws, not the 300 s process running on


def test_emi_is_off_by_default():
    assert ReadoutConfig().emi_rate_hz == 0
    counts = Teensy(only(emi_amplitude_counts=1000.0), seed=4).read_batch(frames(10_000))
    np.testing.assert_array_equal(counts, 500)


def test_emi_bursts_when_enabled():
    coupling = (1.0, 0.5, 0.0, 1.0, 1.0, 1.0)
    config = only(emi_rate_hz=1.0, emi_amplitude_counts=30.0, emi_coupling=coupling)
    counts = Teensy(config, seed=5).read_batch(frames(20_000))  # 200 s, ~200 bursts of 10-100 ms
    hit = counts[:, 0] != 500
    assert 0.02 < hit.mean() < 0.12
    np.testing.assert_array_equal(counts[:, 2], 500)  # uncoupled pin
    np.testing.assert_array_equal(counts[:, 0], counts[:, 3])  # one common source
    std = (counts[hit] - 500.0).std(axis=0)
    assert 25 < std[0] < 35 and 0.4 < std[1] / std[0] < 0.6
    starts = np.flatnonzero(hit[1:] & ~hit[:-1])
    assert 100 < len(starts) < 300
    assert (np.diff(np.flatnonzero(np.diff(hit))) <= 10).mean() > 0.5  # bursts last up to 10 frames


def test_same_seed_same_counts_and_seeds_differ():
    config = dataclasses.replace(ReadoutConfig.noisy(), emi_rate_hz=1.0)
    c = frames(500)
    a = Teensy(config, seed=7).read_batch(c)
    np.testing.assert_array_equal(a, Teensy(config, seed=7).read_batch(c))
    assert np.any(a != Teensy(config, seed=8).read_batch(c))
    g1 = Teensy(config, np.random.default_rng(7)).read_batch(c)
    np.testing.assert_array_equal(g1, Teensy(config, np.random.default_rng(7)).read_batch(c))


def test_batch_equals_frame_by_frame_and_reset_replays():
    config = dataclasses.replace(
        ReadoutConfig.noisy(), emi_rate_hz=5.0, drift_std_counts=20.0, gain_drift_std=0.01, drift_time_constant_s=5.0
    )
    rng = np.random.default_rng(0)
    c = rng.uniform(6, 12, size=(3000, 6)) * PF
    teensy = Teensy(config, seed=9)
    batch = teensy.read_batch(c)
    teensy.reset()
    one_by_one = np.stack([teensy.read(frame) for frame in c])
    np.testing.assert_array_equal(batch, one_by_one)
    teensy.reset()
    chunks = np.concatenate([teensy.read_batch(part) for part in np.array_split(c, [1, 7, 400, 401, 2500])])
    np.testing.assert_array_equal(batch, chunks)


def test_scan_times():
    config = ReadoutConfig()
    t = config.scan_times(2.0, 3)
    assert t.shape == (3, 6)
    np.testing.assert_allclose(t[1], 2.01 + np.arange(6) / 600)
    assert np.all(np.diff(t.ravel()) > 0)
    np.testing.assert_allclose(np.diff(t.ravel()), 1 / 600)
    assert config.scan_times(0.0, 0).shape == (0, 6)


def test_counts_to_capacitance_inverts_the_gain():
    config = ReadoutConfig()
    np.testing.assert_allclose(counts_to_capacitance([50, 500, 65535], config), [1 * PF, 10 * PF, 1310.7 * PF])


@pytest.mark.parametrize(
    "capacitance, match",
    [
        (np.full(6, np.nan), "finite"),
        (np.full(6, np.inf), "finite"),
        (np.full(6, -1 * PF), "non-negative"),
        (np.full(5, PF), "shape"),
        (np.full((1, 6), PF), "shape"),
    ],
)
def test_read_rejects_bad_capacitance(capacitance, match):
    with pytest.raises(ValueError, match=match):
        Teensy(ReadoutConfig(), seed=0).read(capacitance)


@pytest.mark.parametrize("capacitance", [np.full((4, 5), PF), np.full(6, PF), np.full((2, 6), np.nan)])
def test_read_batch_rejects_bad_capacitance(capacitance):
    with pytest.raises(ValueError, match="capacitance"):
        Teensy(ReadoutConfig(), seed=0).read_batch(capacitance)


@pytest.mark.parametrize(
    "fields",
    [
        {"counts_per_farad": 0.0},
        {"noise_std_counts": (1.0,) * 5},
        {"noise_std_counts": 0.5},
        {"noise_std_counts": (-1.0,) + (1.0,) * 5},
        {"drift_std_counts": math.nan},
        {"gain_drift_std": -1e-3},
        {"drift_time_constant_s": 0.0},
        {"emi_rate_hz": -1.0},
        {"emi_duration_s": (0.1, 0.01)},
        {"emi_duration_s": (0.1,)},
        {"emi_coupling": (1.0,) * 7},
        {"max_counts": 0},
    ],
)
def test_config_rejects_bad_fields(fields):
    with pytest.raises(ValueError):
        ReadoutConfig(**fields)


@pytest.mark.parametrize("seed", [-1, 1.5, "seed", True])
def test_rejects_bad_seed(seed):
    with pytest.raises(ValueError, match="seed"):
        Teensy(ReadoutConfig(), seed)


def test_other_bad_inputs():
    with pytest.raises(ValueError, match="finite"):
        counts_to_capacitance([1.0, math.nan], ReadoutConfig())
    with pytest.raises(ValueError, match="n must"):
        ReadoutConfig().scan_times(0.0, -1)
    with pytest.raises(ValueError, match="t0"):
        ReadoutConfig().scan_times(math.inf, 2)
