"""Algorithm 2's pieces: the action as a pose step, the PD law, progress, and the force stop."""

import numpy as np
import pytest

from capsim import constants, geometry
from capsim.learning.estimators import GroundTruth, OpenLoop
from capsim.loop import follow
from capsim.loop import policy as policies
from capsim.sensing.sensor import Sensor
from capsim.world import human, scene, traversal


def test_a_step_moves_the_label_by_the_action():
    capsules = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.04]])
    limb_frame = traversal.surface_pose(capsules[0], 0.5, 0.0, 1.0)
    y = np.array([0.01, 0.05, 0.1, -0.2])
    u = np.array([-0.004, 0.003, 0.02, 0.05])
    pose = limb_frame @ geometry.label_pose(y)
    np.testing.assert_allclose(human.sensor_label(pose, capsules), y, atol=1e-12)
    moved = pose @ follow.step_transform(y, u)
    np.testing.assert_allclose(human.sensor_label(moved, capsules), y + u, atol=1e-12)
    # At y_hat = 0 the step is a plain translation and rotation of the sensor frame.
    plain = follow.step_transform(np.zeros(4), np.array([0.01, 0.02, 0.0, 0.0]))
    np.testing.assert_allclose(plain[:3, 3], [0.0, 0.01, 0.02])
    np.testing.assert_allclose(plain[:3, :3], np.eye(3))


def test_level_removes_roll_and_keeps_the_heading():
    pitched = traversal.surface_pose(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.866, 0.03]), 0.5, 0.01, 1.0)
    rolled = pitched.copy()
    c, s = np.cos(0.7), np.sin(0.7)
    rolled[:3, :3] = pitched[:3, :3] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    level = follow.level(rolled)
    np.testing.assert_allclose(level[:3, 0], rolled[:3, 0], atol=1e-12)
    np.testing.assert_allclose(level[:3, 3], rolled[:3, 3])
    assert abs(level[2, 1]) < 1e-12 and level[2, 2] > 0
    np.testing.assert_allclose(level[:3, :3].T @ level[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(level, pitched, atol=1e-12)  # surface_pose has no roll
    upright = np.eye(4)
    upright[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    with pytest.raises(ValueError, match="vertical"):
        follow.level(upright)


def test_pd_law_uses_the_papers_gains():
    policy = policies.ContourPolicy(GroundTruth(), policies.STATIC_GAINS, policies.DRESSING_TARGET)
    first = np.array([0.02, 0.07, 0.1, -0.1])
    u, estimate = policy(np.zeros((50, 6)), first)
    np.testing.assert_array_equal(estimate, first)
    np.testing.assert_allclose(u, np.array([0.025, 0.025, 0.1, 0.1]) * (policies.DRESSING_TARGET - first))
    second = first + np.array([0.01, 0.0, 0.0, 0.0])
    u, _ = policy(np.zeros((50, 6)), second)
    rate = -(second - first) / constants.CONTROL_PERIOD
    kp, kd = np.array(policies.STATIC_GAINS.kp), np.array(policies.STATIC_GAINS.kd)
    expected = kp * (policies.DRESSING_TARGET - second) + kd * rate
    np.testing.assert_allclose(u, expected)
    assert policies.MOTION_GAINS.kp == (0.2, 0.2, 0.1, 0.1)


def test_open_loop_commands_nothing():
    # Several calls with different truths: the proportional and the derivative term must both
    # act on the estimate (always y_desired), never on the truth.
    for options in (policies.LoopOptions(), policies.LoopOptions.without(*policies.LOOP_OPTIONS)):
        policy = policies.ContourPolicy(OpenLoop(policies.BATHING_TARGET), policies.STATIC_GAINS,
                                        policies.BATHING_TARGET, options=options)
        for truth in ([0.05, 0.2, 0.3, 0.1], [-0.03, 0.0, -0.2, 0.3], [0.0, 0.1, 0.0, 0.0]):
            u, estimate = policy(np.zeros((50, 6)), np.array(truth))
            np.testing.assert_array_equal(u, np.zeros(4))
            np.testing.assert_array_equal(estimate, policies.BATHING_TARGET)


class _Replay:
    """Reports the given estimates one after another."""

    name = "replay"

    def __init__(self, estimates):
        self.estimates = iter(np.asarray(estimates, dtype=float))

    def __call__(self, window, truth):
        return next(self.estimates)


def _rates(estimates, options):
    """The derivative term's rate (de/dt) at every call, with kp = 0 and kd = 1."""
    gains = policies.Gains(kp=(0.0,) * 4, kd=(1.0,) * 4)
    policy = policies.ContourPolicy(_Replay(estimates), gains, np.zeros(4), options=options)
    return np.array([policy(np.zeros((50, 6)), np.zeros(4))[0] for _ in estimates])


def test_rate_filter_fits_the_slope_of_the_last_half_second():
    ramp = np.outer(0.1 * np.arange(12), [0.01, 0.02, 0.0, -0.05])  # estimates rising linearly
    no_limit = policies.LoopOptions(limit_to_range=False)
    rates = _rates(ramp, no_limit)
    np.testing.assert_array_equal(rates[0], np.zeros(4))
    np.testing.assert_allclose(rates[1:], -np.tile([0.01, 0.02, 0.0, -0.05], (11, 1)), atol=1e-12)
    # Tick-to-tick jitter of +-1 cm: the fitted slope over 5 ticks amplifies it far less.
    jitter = np.outer((-1.0) ** np.arange(40), [0.01, 0.0, 0.0, 0.0])
    filtered = _rates(jitter, no_limit)[5:, 0]
    raw = _rates(jitter, policies.LoopOptions(rate_filter=False, limit_to_range=False))[5:, 0]
    np.testing.assert_allclose(np.abs(raw), 0.02 / constants.CONTROL_PERIOD)
    assert np.abs(filtered).max() < 0.25 * np.abs(raw).min()


def test_the_commanded_label_stays_in_the_training_range():
    far = np.array([0.0, 0.30, 0.6, -0.6])  # estimate outside S
    gains = policies.Gains(kp=(0.5,) * 4, kd=(0.0,) * 4)
    limited = policies.ContourPolicy(_Replay([far]), gains, np.array([0.0, 0.40, 0.8, -0.8]))
    u, _ = limited(np.zeros((50, 6)), np.zeros(4))
    np.testing.assert_allclose(far + u, [0.0, 0.15, np.pi / 8, -np.pi / 8])
    free = policies.ContourPolicy(_Replay([far]), gains, np.array([0.0, 0.40, 0.8, -0.8]),
                                options=policies.LoopOptions(limit_to_range=False))
    u, _ = free(np.zeros((50, 6)), np.zeros(4))
    np.testing.assert_allclose(u, 0.5 * np.array([0.0, 0.10, 0.2, -0.2]))


def test_within_lead_keeps_the_target_near_the_measured_pose():
    measured = traversal.surface_pose(np.array([0.0, 0.0, 0.0, 1.0, 0.2, 0.1, 0.04]), 0.3, 0.05, 1.0)
    near = measured @ follow.step_transform(np.zeros(4), np.array([0.004, -0.006, 0.02, 0.03]))
    np.testing.assert_allclose(follow.within_lead(near, measured), near, atol=1e-12)
    far = measured @ follow.step_transform(np.zeros(4), np.array([0.05, -0.2, 0.4, 0.0]))
    far[:3, 3] += measured[:3, 0] * 0.3
    pulled = follow.within_lead(far, measured)
    relative = np.linalg.solve(measured, pulled)
    np.testing.assert_allclose(np.abs(relative[:3, 3]), follow.MAX_LEAD, atol=1e-12)
    angle = np.arccos(np.clip((np.trace(relative[:3, :3]) - 1) / 2, -1, 1))
    assert angle == pytest.approx(follow.MAX_LEAD_ANGLE)
    np.testing.assert_allclose(relative[:3, :3].T @ relative[:3, :3], np.eye(3), atol=1e-12)


def test_a_contact_task_lets_the_target_press_into_the_limb():
    measured = traversal.surface_pose(np.array([0.0, 0.0, 0.0, 1.0, 0.2, 0.1, 0.04]), 0.3, 0.05, 1.0)
    pressing, lifting = np.eye(4), np.eye(4)
    pressing[:3, 3] = [0.0, 0.0, -0.04]  # 4 cm into the limb along the sensor normal
    lifting[:3, 3] = [0.0, 0.0, 0.04]
    for limit, expected in ((follow.MAX_LEAD, -follow.MAX_LEAD), (np.inf, -0.04)):
        relative = np.linalg.solve(measured, follow.within_lead(measured @ pressing, measured, limit))
        assert relative[2, 3] == pytest.approx(expected)
        relative = np.linalg.solve(measured, follow.within_lead(measured @ lifting, measured, limit))
        assert relative[2, 3] == pytest.approx(follow.MAX_LEAD)  # away from the limb the band holds


def test_loop_options_by_name():
    assert policies.LoopOptions.without("rate_filter") == policies.LoopOptions(rate_filter=False)
    with pytest.raises(ValueError, match="unknown loop option"):
        policies.LoopOptions.without("windup")


def test_traversal_progress_inverts_traversal_pose():
    capsules = scene.build_scene("participant2", "bathing_leg", start_height=0.02).limb_capsules_world()
    length = traversal.traversal_length(capsules, "leg")
    for distance in (0.0, 0.1, 0.3, length):
        point = traversal.traversal_pose(capsules, "leg", distance, 0.0)[:3, 3]
        assert traversal.traversal_progress(capsules, "leg", point) == pytest.approx(distance, abs=1e-6)


def test_driving_the_tool_into_the_limb_trips_the_force_stop():
    # Without the anti-windup band the target runs on into the limb until the force stop trips.
    built = scene.build_scene("participant1", "dressing", start_height=0.05)
    follower = follow.Follower(built, Sensor(cover="gown"), force_threshold=10.0, seed=0, avoid_collisions=False,
                               options=policies.LoopOptions(anti_windup=False))
    follower.start()
    assert follower.window.shape == (50, 6)
    for _ in range(60):
        follower.act(np.array([0.0, -0.01, 0.0, 0.0]))
        if follower.stop_reason is not None:
            break
    assert follower.stop_reason == "force"
    assert "exceeded the 10 N threshold" in follower.controller.monitor.message
    assert follower.controller.monitor.trip_force > 10.0


def test_the_anti_windup_band_bounds_how_far_the_target_runs_into_the_limb():
    built = scene.build_scene("participant1", "dressing", start_height=0.05)
    follower = follow.Follower(built, Sensor(cover="gown"), force_threshold=10.0, seed=0, avoid_collisions=False)
    follower.start()
    follower.controller.monitor.lookahead = 0.0  # the band alone: the rate-aware stop trips on this push at ~3 N
    for _ in range(60):
        follower.act(np.array([0.0, -0.01, 0.0, 0.0]))
        lead = np.linalg.solve(built.sensor_pose(), follower.target)[:3, 3]
        assert np.all(np.abs(lead) <= 1.1 * follow.MAX_LEAD)  # the band, up to the levelled roll
    assert follower.stop_reason is None  # pressing by at most 1 cm of compliance stays under 10 N
    assert np.linalg.norm(follower.forces, axis=1).max() < 10.0


def test_follower_rejects_bad_actions():
    built = scene.build_scene("participant1", "dressing")
    follower = follow.Follower(built, Sensor(cover="gown"), force_threshold=10.0, seed=0)
    with pytest.raises(RuntimeError, match="start"):
        follower.act(np.zeros(4))
    follower.start()
    with pytest.raises(ValueError, match="4 finite"):
        follower.act(np.array([np.nan, 0.0, 0.0, 0.0]))


def test_the_rate_aware_stop_is_a_loop_option():
    for options, lookahead in ((policies.LoopOptions(), follow.FORCE_LOOKAHEAD),
                               (policies.LoopOptions.without("rate_aware_stop"), 0.0)):
        built = scene.build_scene("participant1", "dressing", start_height=0.05)
        follower = follow.Follower(built, Sensor(cover="gown"), force_threshold=10.0, seed=0, options=options)
        assert follower.controller.monitor.lookahead == 0.0  # the first window holds the start
        follower.start()
        assert follower.controller.monitor.lookahead == lookahead
