"""Control: inverse kinematics, the Cartesian controller and the force monitor."""

import logging

import mujoco
import numpy as np
import pytest

from capsim import geometry
from capsim.world import control, ik, robot, scene, traversal


@pytest.fixture
def dressing() -> scene.Scene:
    return scene.build_scene("training", "dressing")


def _start(built: scene.Scene, height: float) -> np.ndarray:
    return traversal.start_pose(built.limb_capsules_world(), built.posture, height)


def _tool_clearance(built: scene.Scene) -> float:
    model, data = built.model, built.data
    return min(
        mujoco.mj_geomDistance(model, data, model.geom(tool).id, model.geom(limb).id, 0.2, None)
        for tool in scene.TOOL_GEOMS
        for limb in scene.LIMB_GEOMS
    )


def test_solve_ik_converges_within_the_joint_limits(dressing):
    target = _start(dressing, 0.03)
    result = ik.solve_ik(dressing.model, target)
    assert result.converged
    assert result.position_error < 1e-4 and result.rotation_error < 1e-3
    dressing.set_joint_positions(result.q[dressing.arm_qpos_index])
    position_error, rotation_error = geometry.pose_error(dressing.sensor_pose(), target)
    assert position_error < 1e-4 and rotation_error < 1e-3
    model = dressing.model
    limited = model.jnt_limited.astype(bool)
    q = result.q[model.jnt_qposadr[limited]]
    assert np.all((model.jnt_range[limited, 0] <= q) & (q <= model.jnt_range[limited, 1]))
    unlimited = result.q[dressing.arm_qpos_index][[4, 6]]
    assert np.all((-np.pi <= unlimited) & (unlimited < np.pi))


def test_solve_ik_is_deterministic(dressing):
    target = _start(dressing, 0.08)
    first = ik.solve_ik(dressing.model, target)
    np.testing.assert_array_equal(first.q, ik.solve_ik(dressing.model, target).q)


def test_solve_ik_reports_an_unreachable_target(dressing):
    target = np.eye(4)
    target[:3, 3] = [3.0, 0.0, 1.0]
    result = ik.solve_ik(dressing.model, target, max_iterations=20)
    assert not result.converged
    assert result.position_error > 1.5


def test_solve_ik_rejects_bad_input(dressing):
    with pytest.raises(ValueError, match="4x4"):
        ik.solve_ik(dressing.model, np.eye(3))
    with pytest.raises(ValueError, match="4x4"):
        ik.solve_ik(dressing.model, np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="rotation"):
        ik.solve_ik(dressing.model, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="q0"):
        ik.solve_ik(dressing.model, np.eye(4), np.zeros(3))


def test_force_monitor_trips_once_and_says_so(caplog):
    monitor = control.ForceMonitor(threshold=10.0)
    assert not monitor.check(np.array([0.0, 6.0, 7.9]), 0.5)
    with caplog.at_level(logging.WARNING, logger="capsim.world.control"):
        assert monitor.check(np.array([0.0, 6.0, 8.1]), 0.75)
    assert monitor.tripped and monitor.trip_force == pytest.approx(10.08, abs=0.01)
    assert monitor.trip_time == 0.75
    assert "10.08 N" in monitor.message and "0.750 s" in monitor.message
    assert monitor.message in caplog.text
    assert monitor.check(np.zeros(3), 1.0), "a tripped monitor stays tripped"
    assert monitor.trip_time == 0.75
    monitor.reset()
    assert not monitor.tripped and monitor.message is None


def test_the_rate_aware_monitor_trips_on_a_steady_rise():
    dt = 0.002
    rising = control.ForceMonitor(threshold=20.0, lookahead=0.1)
    for t in np.arange(0.0, 0.2, dt):  # 5 N rising at 100 N/s: 10 N now is 20 N in 100 ms
        if rising.check(np.array([0.0, 0.0, 5.0 + 100.0 * t]), t):
            break
    assert rising.trip_force == pytest.approx(10.0, abs=0.25)
    assert "rising to" in rising.message


def test_force_monitor_rejects_bad_input():
    for threshold in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="threshold"):
            control.ForceMonitor(threshold)
    with pytest.raises(ValueError, match="force reading"):
        control.ForceMonitor().check(np.array([np.nan, 0.0, 0.0]), 0.0)
    with pytest.raises(ValueError, match="force reading"):
        control.ForceMonitor().check(np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="force reading"):
        control.ForceMonitor().check(np.zeros((1, 3)), 0.0)
    with pytest.raises(ValueError, match="force reading"):
        control.ForceMonitor().check([0.0, float("inf"), 0.0], 0.0)


def test_force_monitor_reads_any_three_numbers_alike():
    readings = [np.array([1.0, -2.0, 2.0]), [1.0, -2.0, 2.0], (1, -2, 2), np.array([1, -2, 2], dtype=np.float32)]
    for force in readings:
        monitor = control.ForceMonitor(threshold=10.0)
        assert not monitor.check(force, 0.0)
        assert monitor.magnitude == 3.0 and type(monitor.magnitude) is float


def test_controller_brings_the_sensor_to_its_target(dressing):
    controller = control.Controller(dressing)
    start = dressing.sensor_pose()
    target = traversal.traversal_poses(dressing.limb_capsules_world(), "arm", 0.04, 5)[2]
    limits = np.array(list(robot.JOINT_VELOCITY_LIMITS.values()))
    dofs = [dressing.model.joint(name).dofadr[0] for name in robot.ARM_JOINTS]
    controller.set_target(target)
    fastest = np.zeros(len(dofs))
    travel = []
    for _ in range(40):
        where = dressing.sensor_pose()[:3, 3]
        controller.step()
        fastest = np.maximum(fastest, np.abs(dressing.data.qvel[dofs]))
        travel.append(np.linalg.norm(dressing.sensor_pose()[:3, 3] - where))
    position_error, rotation_error = geometry.pose_error(dressing.sensor_pose(), target)
    assert position_error < 0.003 and rotation_error < 0.02
    assert np.all(fastest < limits)
    # The sensor moved at about the speed limit, not in one jump.
    assert max(travel) < 1.3 * controller.max_speed * controller.control_period
    assert sum(travel) > 0.9 * np.linalg.norm(target[:3, 3] - start[:3, 3])
    assert dressing.time == pytest.approx(4.0)
    assert not controller.halted


@pytest.mark.parametrize("gains", ["soft-pd", "lab"])
def test_force_monitor_halts_the_arm_driven_into_the_limb(dressing, gains):
    controller = control.Controller(dressing, avoid_collisions=False, monitor=control.ForceMonitor(10.0),
                                    gains=robot.ARM_GAINS[gains])
    controller.set_target(_start(dressing, -0.08))
    timestep = dressing.model.opt.timestep
    for _ in range(3000):
        controller.step(timestep)
        if np.linalg.norm(dressing.ft_force()) > 10.0:
            break
    # The targets froze on the very physics step on which the force first passed 10 N (and the
    # integral, where the gains have one, was emptied: the targets are the joint positions).
    assert controller.halted
    assert controller.monitor.trip_time == pytest.approx(dressing.time)
    assert "exceeded the 10 N threshold" in controller.monitor.message
    frozen = dressing.data.ctrl.copy()
    np.testing.assert_allclose(frozen, dressing.joint_positions())
    where = dressing.sensor_pose()[:3, 3]
    controller.step(1.0)
    np.testing.assert_array_equal(dressing.data.ctrl, frozen)
    assert np.linalg.norm(dressing.sensor_pose()[:3, 3] - where) < 0.005


def _sag_under_a_steady_push(built: scene.Scene, gains: robot.JointGains, seconds: float) -> float:
    """How far (m) a steady 5 N push down on the palm moves the held tool frame after `seconds`."""
    controller = control.Controller(built, avoid_collisions=False, gains=gains)
    controller.step(0.5)
    start = built.data.site(robot.TOOL_FRAME_SITE).xpos.copy()
    built.data.xfrc_applied[built.model.body("r_gripper_palm_link").id, :3] = (0.0, 0.0, -5.0)
    controller.step(seconds)
    return float(np.linalg.norm(built.data.site(robot.TOOL_FRAME_SITE).xpos - start))


def test_a_gain_set_is_loaded_and_its_integral_takes_up_a_steady_load():
    lab = robot.ARM_GAINS["lab"]
    without_integral = robot.JointGains(p=lab.p, d=lab.d, i=(0.0,) * 7, i_clamp=(0.0,) * 7, source="")
    built = scene.build_scene("training", "dressing")
    control.Controller(built, gains=lab)
    order = [robot.ARM_JOINTS.index(built.model.joint(j).name) for j in built.model.actuator_trnid[:, 0]]
    np.testing.assert_array_equal(built.model.actuator_gainprm[:, 0], np.array(lab.p)[order])
    np.testing.assert_array_equal(built.model.actuator_biasprm[:, 2], -np.array(lab.d)[order])
    pd_sag = _sag_under_a_steady_push(scene.build_scene("training", "dressing"), without_integral, 6.0)
    pid_sag = _sag_under_a_steady_push(scene.build_scene("training", "dressing"), lab, 6.0)
    soft_sag = _sag_under_a_steady_push(scene.build_scene("training", "dressing"), robot.ARM_GAINS["soft-pd"], 6.0)
    # 5 N down on the palm: 1.7 mm on the lab's gains as a PD, 8 mm on the softer default arm;
    # the lab's integral terms (p / i = 1-3 s) take the steady load up within seconds.
    assert 0.001 < pd_sag < soft_sag
    assert pid_sag < 0.05 * pd_sag


def test_collision_avoidance_keeps_the_tool_off_the_limb(dressing):
    controller = control.Controller(dressing)
    controller.set_target(_start(dressing, -0.08))
    closest = np.inf
    for _ in range(30):
        controller.step()
        closest = min(closest, _tool_clearance(dressing))
    assert closest > 0.0
    assert not controller.halted
    assert np.linalg.norm(dressing.ft_force()) < 0.5


def test_controller_rejects_bad_input(dressing):
    with pytest.raises(ValueError, match="control_period"):
        control.Controller(dressing, control_period=0.003)
    with pytest.raises(ValueError, match="speed limits"):
        control.Controller(dressing, max_speed=0.0)
    controller = control.Controller(dressing)
    with pytest.raises(ValueError, match="duration"):
        controller.step(-0.1)
    with pytest.raises(ValueError, match="duration"):
        controller.step(0.003)
    with pytest.raises(ValueError, match="4x4"):
        controller.set_target(np.eye(3))
