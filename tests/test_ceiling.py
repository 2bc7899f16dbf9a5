"""Tests for capsim.sensing.ceiling: the Cramér-Rao algebra, the Jacobian, the window covariance, the pose."""

import math

import numpy as np
import pytest

from capsim import geometry
from capsim.sensing import ceiling
from capsim.sensing.layout import electrode_centers
from capsim.sensing.readout import ReadoutConfig
from capsim.world import human


def test_crb_of_a_decoupled_linear_model_is_noise_over_gain():
    # Outputs 0-3 each read by one pin with gain g_i and variance s_i; pins 4, 5 read nothing.
    gains, variances = np.array([2.0, 0.5, 10.0, 1e-3]), np.array([0.04, 1.0, 0.25, 4.0, 1.0, 1.0])
    jac = np.zeros((6, 4))
    jac[np.arange(4), np.arange(4)] = gains
    cov = np.diag(variances)
    np.testing.assert_allclose(ceiling.fisher_information(jac, cov), np.diag(gains**2 / variances[:4]))
    np.testing.assert_allclose(ceiling.crb(jac, cov), np.sqrt(variances[:4]) / gains)


def test_crb_matches_the_inverse_fisher_information_with_correlated_noise_and_mixed_units():
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(6, 4)) * np.array([1e3, 1e3, 3.0, 3.0])  # counts per m and per rad
    a = rng.normal(size=(6, 6))
    cov = a @ a.T + 0.1 * np.eye(6)
    expected = np.sqrt(np.diag(np.linalg.inv(jac.T @ np.linalg.inv(cov) @ jac)))
    np.testing.assert_allclose(ceiling.crb(jac, cov), expected, rtol=1e-9)
    # Batched over poses, with one covariance for all.
    np.testing.assert_allclose(ceiling.crb(np.stack([jac, 2 * jac]), cov), [expected, expected / 2], rtol=1e-9)


def test_crb_is_infinite_for_an_output_no_reading_sees_and_for_a_degenerate_pair():
    jac = np.zeros((6, 4))
    jac[0, 0], jac[1, 1], jac[2, 2] = 1.0, 2.0, 4.0
    bound = ceiling.crb(jac, np.eye(6))
    np.testing.assert_allclose(bound[:3], [1.0, 0.5, 0.25])
    assert bound[3] == math.inf
    jac[:, 3] = jac[:, 2]  # theta_z moves the readings exactly as theta_y does
    assert np.all(ceiling.crb(jac, np.eye(6)) == math.inf)


def test_window_covariance_by_hand():
    readout = ReadoutConfig(noise_std_counts=(1.0, 2.0, 0.0, 0.0, 0.0, 0.0), drift_std_counts=0.5,
                            gain_drift_std=0.01)
    m = np.array([100.0, 200.0, 0.0, 0.0, 0.0, 0.0])
    cov = ceiling.window_covariance(m, readout, window=10, rounding=False)
    expected = np.diag([0.1, 0.4, 0, 0, 0, 0]) + 0.25 * np.eye(6)
    expected[:2, :2] += [[1.0, 2.0], [2.0, 4.0]]
    np.testing.assert_allclose(cov, expected)
    with_rounding = ceiling.window_covariance(m, readout, window=10)
    np.testing.assert_allclose(with_rounding - cov, np.eye(6) / 120)
    white = ceiling.window_covariance(m, readout, window=10, pin_drift=False, gain_drift=False, rounding=False)
    np.testing.assert_allclose(white, np.diag([0.1, 0.4, 0, 0, 0, 0]))


def test_adding_drift_never_lowers_the_bound():
    rng = np.random.default_rng(0)
    for _ in range(20):
        jac = rng.normal(size=(6, 4)) * np.array([300.0, 600.0, 3.0, 3.0])
        m = rng.uniform(300, 700, 6)
        readout = ReadoutConfig(drift_std_counts=rng.uniform(0, 1), gain_drift_std=rng.uniform(0, 3e-3))
        bound = {flags: ceiling.crb(jac, ceiling.window_covariance(m, readout, pin_drift=flags[0], gain_drift=flags[1]))
                 for flags in ((False, False), (True, False), (False, True), (True, True))}
        for less, more in (((False, False), (True, False)), ((False, False), (False, True)),
                           ((True, False), (True, True)), ((False, True), (True, True))):
            assert np.all(bound[more] >= bound[less] * (1 - 1e-12))
        bigger = ReadoutConfig(drift_std_counts=readout.drift_std_counts * 2, gain_drift_std=readout.gain_drift_std * 2)
        assert np.all(ceiling.crb(jac, ceiling.window_covariance(m, bigger)) >= bound[True, True] * (1 - 1e-12))


def test_jacobian_of_a_quadratic_is_exact_and_batched():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(6, 4)), rng.normal(size=(6, 4))
    f = lambda y: y @ a.T + 0.5 * (y**2) @ b.T
    y = rng.normal(size=(5, 4)) * 0.1
    jac, values = ceiling.jacobian(f, y, np.array([1e-3, 1e-3, 1e-2, 1e-2]))
    np.testing.assert_allclose(jac, a[None] + b[None] * y[:, None, :], atol=1e-9)
    np.testing.assert_allclose(values, f(y))
    single, value = ceiling.jacobian(f, y[0])
    np.testing.assert_allclose(single, jac[0], atol=1e-9)
    assert value.shape == (6,)


def _point_sensor(y: np.ndarray, radius: float = 0.0375) -> np.ndarray:
    """A stand-in sensor: each electrode centre reads 1 / (its distance to the limb's axis line)."""
    capsule = ceiling.straight_limb(y, radius)[:, 0]  # (N, 7)
    p0, u = capsule[:, None, :3], capsule[:, None, 3:6] - capsule[:, None, :3]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    d = electrode_centers()[None] - p0
    d = d - np.sum(d * u, axis=-1, keepdims=True) * u
    return 1.0 / np.linalg.norm(d, axis=-1)


def test_jacobian_of_a_point_electrode_stand_in_matches_the_analytic_one():
    # With the sensor level (theta = 0) the axis runs along x at (y, z) = (-p_y, -(p_z + r)), so
    # electrode k at (x_k, y_k, 0) reads 1 / sqrt((y_k + p_y)^2 + (p_z + r)^2).
    r, y = 0.0375, np.array([0.02, 0.05, 0.0, 0.0])
    jac, m = ceiling.jacobian(_point_sensor, y)
    ey = electrode_centers()[:, 1]
    dy, dz = ey + y[0], y[1] + r
    np.testing.assert_allclose(m, 1 / np.hypot(dy, dz), rtol=1e-12)
    np.testing.assert_allclose(jac[:, 0], -dy / np.hypot(dy, dz) ** 3, rtol=1e-4)
    np.testing.assert_allclose(jac[:, 1], -dz / np.hypot(dy, dz) ** 3, rtol=1e-4)
    # The angle columns against a Richardson extrapolation of two steps.
    coarse, _ = ceiling.jacobian(_point_sensor, y, ceiling.DEFAULT_STEPS * 4)
    fine, _ = ceiling.jacobian(_point_sensor, y, ceiling.DEFAULT_STEPS * 2)
    np.testing.assert_allclose(jac[:, 2:], (4 * fine - coarse)[:, 2:] / 3, rtol=1e-4, atol=1e-6)
    # Yaw under a level sensor moves the off-axis electrodes oppositely, the middle column not at all.
    np.testing.assert_allclose(jac[[1, 4], 3], 0.0, atol=1e-6)


@pytest.mark.parametrize("radius", [0.025, 0.0375, 0.08])
def test_pose_construction_round_trips_through_sensor_label(radius):
    rng = np.random.default_rng(7)
    y = rng.uniform([-0.10, 0.0, -math.pi / 8, -math.pi / 8], [0.10, 0.15, math.pi / 8, math.pi / 8], (50, 4))
    limb = ceiling.limb_frame_capsule(radius)
    capsules = ceiling.straight_limb(y, radius)
    for yi, ci in zip(y, capsules):
        np.testing.assert_allclose(human.sensor_label(geometry.label_pose(yi), limb), yi, atol=1e-12)
        np.testing.assert_allclose(ci, geometry.capsules_in_frame(limb, geometry.label_pose(yi)), atol=1e-15)


def test_centred_level_limb_lies_along_x_below_the_sensor():
    capsule = ceiling.straight_limb(np.array([0.0, 0.05, 0.0, 0.0]), 0.0375)[0]
    np.testing.assert_allclose(capsule, [-0.5, 0.0, -0.0875, 0.5, 0.0, -0.0875, 0.0375], atol=1e-15)
    # Lateral offset p_y puts the sensor at +p_y in the limb frame, so the limb at -p_y in the sensor's.
    shifted = ceiling.straight_limb(np.array([0.03, 0.05, 0.0, 0.0]), 0.0375)[0]
    np.testing.assert_allclose(shifted[[1, 4]], -0.03, atol=1e-15)
    assert ceiling.limb_clearance(np.array([0.0, 0.05, 0.0, 0.0]), 0.0375) == pytest.approx(0.05)


def test_prior_adds_its_information():
    rng = np.random.default_rng(5)
    jac, a = rng.normal(size=(6, 4)), rng.normal(size=(6, 6))
    cov = a @ a.T + np.eye(6)
    prior = np.array([0.05, 0.04, 0.2, 0.2])
    fisher = jac.T @ np.linalg.inv(cov) @ jac + np.diag(prior**-2.0)
    np.testing.assert_allclose(ceiling.crb(jac, cov, prior), np.sqrt(np.diag(np.linalg.inv(fisher))), rtol=1e-9)
    # No reading at all: the prior's spread.
    np.testing.assert_allclose(ceiling.crb(np.zeros((6, 4)), np.eye(6), prior), prior)
    assert np.all(ceiling.crb(jac, cov, prior) <= ceiling.crb(jac, cov))
