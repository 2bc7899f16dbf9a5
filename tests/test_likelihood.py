"""The likelihood estimator: it inverts the fast path, its error follows the readout's noise, it
tracks, it checks its window and never reads the label."""

import numpy as np
import pytest

from capsim.constants import WINDOW
from capsim.errors import ConfigurationError
from capsim.learning.estimators import ESTIMATORS, make_estimator
from capsim.learning.likelihood import Likelihood, radius_prior
from capsim.sensing import ceiling
from capsim.sensing.readout import ReadoutConfig, Teensy
from capsim.sensing.sensor import Sensor

NAN = np.full(4, np.nan)
POSE = np.array([0.01, 0.045, 0.08, -0.1])


@pytest.fixture(scope="module")
def gown():
    return Sensor(cover="gown")


def static_window(estimator: Likelihood, state: np.ndarray) -> np.ndarray:
    """Noise-free window (50, 6) of mean counts at a state (5,)."""
    return np.tile(estimator.readings(state[None])[0], (WINDOW, 1))


def within_1mm_1deg(y_hat: np.ndarray, y: np.ndarray) -> bool:
    error = np.abs(y_hat - y)
    return error[:2].max() < 1e-3 and np.degrees(error[2:]).max() < 1.0


@pytest.mark.parametrize("cover, pose, radius", [("gown", POSE, radius_prior("gown")[0]),
                                                 ("gown", np.array([-0.01, 0.025, 0.0, 0.15]), radius_prior("gown")[0]),
                                                 ("wet_cloth", np.array([0.0, 0.02, 0.0, 0.1]), 0.04)])
def test_recovers_a_noise_free_pose(cover, pose, radius):
    """Counts with no noise (rounding's variance only) give the pose back within half a second of
    calls. Six readings barely tell the radius from the pose, so the MAP of a radius off its prior's
    mean trades between them (experiments/bench_likelihood.py measures that cost); here it is at the mean."""
    estimator = Likelihood(Sensor(cover=cover), ReadoutConfig.ideal())
    window = static_window(estimator, np.r_[pose, radius])
    estimates = [estimator(window, NAN) for _ in range(5)]
    assert within_1mm_1deg(estimates[-1], pose)


def test_error_follows_the_bound(gown):
    """White noise only, at two levels: the estimator's error follows the Cramer-Rao bound."""
    pose, radius, rng = np.array([0.0, 0.03, 0.0, 0.0]), 0.036, np.random.default_rng(0)
    ratios = []
    for scale in (4.0, 1.0):
        readout = ReadoutConfig(noise_std_counts=tuple(scale * np.array(ReadoutConfig().noise_std_counts)),
                                drift_std_counts=0.0, gain_drift_std=0.0)
        estimator = Likelihood(gown, readout)
        counts = estimator.readings(np.r_[pose, radius][None])[0]
        errors = []
        for _ in range(16):
            estimator.reset()
            window = Teensy(readout, int(rng.integers(2**31))).read_batch(np.tile(counts / readout.counts_per_farad, (WINDOW, 1)))
            errors.append(estimator(window, NAN) - pose)
        jac, m = ceiling.jacobian(ceiling.limb_readings(gown, radius, readout), pose)
        bound = ceiling.crb(jac, ceiling.window_covariance(m, readout))
        ratios.append(np.sqrt(np.mean(np.square(errors), axis=0)) / bound)
    ratios = np.array(ratios)
    assert np.all((ratios > 0.4) & (ratios < 2.0)), ratios


def test_tracking_converges_over_calls(gown):
    pose = np.array([0.01, 0.02, 0.08, -0.1])
    estimator = Likelihood(gown, ReadoutConfig.ideal())
    window = static_window(estimator, np.r_[pose, 0.03])
    estimator(window, NAN)
    estimator.state = np.r_[pose + np.array([0.01, 0.01, 0.1, 0.1]), 0.03]  # a track that slipped
    estimates = [estimator(window, NAN) for _ in range(12)]
    assert not within_1mm_1deg(estimates[0], pose) and within_1mm_1deg(estimates[-1], pose)


def test_checks_its_window(gown):
    estimator = Likelihood(gown)
    with pytest.raises(ValueError):
        estimator(np.zeros((49, 6)), NAN)
    window = static_window(estimator, np.r_[POSE, 0.036])
    window[3, 2] = np.nan
    with pytest.raises(ValueError):
        estimator(window, NAN)


def test_deterministic_and_blind_to_truth(gown):
    a, b = Likelihood(gown), Likelihood(gown)
    window = np.rint(static_window(a, np.r_[POSE, 0.036]))
    first = [a(window, NAN) for _ in range(3)]
    second = [b(window, POSE) for _ in range(3)]
    np.testing.assert_array_equal(first, second)
    assert np.all(np.isfinite(first))
    a.reset()
    np.testing.assert_array_equal(a(window, NAN), first[0])


def test_radius_prior_spans_the_people():
    mean, std = radius_prior("gown")
    assert 0.03 < mean < 0.045 and 0.004 < std < 0.012
    with pytest.raises(ValueError):
        radius_prior("towel")


def test_registered(gown):
    assert "likelihood" in ESTIMATORS
    estimator = make_estimator("likelihood", model=None, cover="gown", desired=np.zeros(4))
    assert isinstance(estimator, Likelihood) and estimator.sensor == gown and estimator.normalisation is None
    with pytest.raises(ConfigurationError):
        make_estimator("likelyhood", model=None, cover="gown", desired=np.zeros(4))
