"""Algorithm 2's pieces: the action as a pose step, the PD law, progress, and the force stop."""

import numpy as np
import pytest

from capsim import follow, human, scene
from capsim.sensor import Sensor


def test_a_step_moves_the_label_by_the_action():
    capsules = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.04]])
    limb_frame = scene.surface_pose(capsules[0], 0.5, 0.0, 1.0)
    y = np.array([0.01, 0.05, 0.1, -0.2])
    u = np.array([-0.004, 0.003, 0.02, 0.05])
    pose = limb_frame @ follow.label_pose(y)
    np.testing.assert_allclose(human.sensor_label(pose, capsules), y, atol=1e-12)
    moved = pose @ follow.step_transform(y, u)
    np.testing.assert_allclose(human.sensor_label(moved, capsules), y + u, atol=1e-12)
    # At y_hat = 0 the step is a plain translation and rotation of the sensor frame.
    plain = follow.step_transform(np.zeros(4), np.array([0.01, 0.02, 0.0, 0.0]))
    np.testing.assert_allclose(plain[:3, 3], [0.0, 0.01, 0.02])
    np.testing.assert_allclose(plain[:3, :3], np.eye(3))


def test_level_removes_roll_and_keeps_the_heading():
    pitched = scene.surface_pose(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.866, 0.03]), 0.5, 0.01, 1.0)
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
    policy = follow.ContourPolicy(follow.GroundTruth(), follow.STATIC_GAINS, follow.DRESSING_TARGET)
    first = np.array([0.02, 0.07, 0.1, -0.1])
    u, estimate = policy(np.zeros((50, 6)), first)
    np.testing.assert_array_equal(estimate, first)
    np.testing.assert_allclose(u, np.array([0.025, 0.025, 0.1, 0.1]) * (follow.DRESSING_TARGET - first))
    second = first + np.array([0.01, 0.0, 0.0, 0.0])
    u, _ = policy(np.zeros((50, 6)), second)
    rate = -(second - first) / follow.CONTROL_PERIOD
    kp, kd = np.array(follow.STATIC_GAINS.kp), np.array(follow.STATIC_GAINS.kd)
    expected = kp * (follow.DRESSING_TARGET - second) + kd * rate
    np.testing.assert_allclose(u, expected)
    assert follow.MOTION_GAINS.kp == (0.2, 0.2, 0.1, 0.1)


def test_open_loop_commands_nothing():
    policy = follow.ContourPolicy(follow.OpenLoop(follow.BATHING_TARGET), follow.STATIC_GAINS, follow.BATHING_TARGET)
    u, _ = policy(np.zeros((50, 6)), np.array([0.05, 0.2, 0.3, 0.1]))
    np.testing.assert_array_equal(u, np.zeros(4))


def test_traversal_progress_inverts_traversal_pose():
    capsules = scene.build_scene("participant2", "bathing_leg", start_height=0.02).limb_capsules_world()
    length = scene.traversal_length(capsules, "leg")
    for distance in (0.0, 0.1, 0.3, length):
        point = scene.traversal_pose(capsules, "leg", distance, 0.0)[:3, 3]
        assert scene.traversal_progress(capsules, "leg", point) == pytest.approx(distance, abs=1e-6)


def test_driving_the_tool_into_the_limb_trips_the_force_stop():
    built = scene.build_scene("participant1", "dressing", start_height=0.05)
    follower = follow.Follower(built, Sensor(cover="gown"), force_threshold=10.0, seed=0, avoid_collisions=False)
    follower.start()
    assert follower.window.shape == (50, 6)
    for _ in range(60):
        follower.act(np.array([0.0, -0.01, 0.0, 0.0]))
        if follower.stop_reason is not None:
            break
    assert follower.stop_reason == "force"
    assert "exceeded the 10 N threshold" in follower.controller.monitor.message
    assert follower.controller.monitor.trip_force > 10.0


def test_follower_rejects_bad_actions():
    built = scene.build_scene("participant1", "dressing")
    follower = follow.Follower(built, Sensor(cover="gown"), force_threshold=10.0, seed=0)
    with pytest.raises(RuntimeError, match="start"):
        follower.act(np.zeros(4))
    follower.start()
    with pytest.raises(ValueError, match="4 finite"):
        follower.act(np.array([np.nan, 0.0, 0.0, 0.0]))
