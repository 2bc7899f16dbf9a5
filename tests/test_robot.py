"""The robot and tool assets: kinematics against the published PR2 chain, dynamics, the tool."""

import mujoco
import numpy as np
import pytest

from capsim.world import robot, scene

# The PR2 right-arm chain (PAPER.md): joint, origin offset from the parent, axis, limits.
CHAIN = [
    ("r_shoulder_pan_joint", (0.0, -0.188, 0.0), "z", (-2.2854, 0.7146)),
    ("r_shoulder_lift_joint", (0.1, 0.0, 0.0), "y", (-0.5236, 1.3963)),
    ("r_upper_arm_roll_joint", (0.0, 0.0, 0.0), "x", (-3.9, 0.8)),
    ("r_elbow_flex_joint", (0.4, 0.0, 0.0), "y", (-2.3213, 0.0)),
    ("r_forearm_roll_joint", (0.0, 0.0, 0.0), "x", None),
    ("r_wrist_flex_joint", (0.321, 0.0, 0.0), "y", (-2.18, 0.0)),
    ("r_wrist_roll_joint", (0.0, 0.0, 0.0), "x", None),
]
TOOL_FRAME_OFFSET = 0.18
TORSO_LIFT_LINK = (-0.05, 0.0, 0.790675)  # base_footprint -> torso_lift_link at zero lift


def _rotation(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _published_tool_frame(q: np.ndarray, torso_lift: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = np.add(TORSO_LIFT_LINK, (0.0, 0.0, torso_lift))
    for (_, offset, axis, _), angle in zip(CHAIN, q):
        step = np.eye(4)
        step[:3, 3] = offset
        step[:3, :3] = _rotation(axis, angle)
        pose = pose @ step
    tool = np.eye(4)
    tool[0, 3] = TOOL_FRAME_OFFSET
    return pose @ tool


def _random_joints(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(*limits) if limits else rng.uniform(-np.pi, np.pi) for *_, limits in CHAIN])


@pytest.fixture(scope="module")
def arm() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(scene.ARM_XML))
    return model, mujoco.MjData(model)


def _site_pose(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = data.site(name).xmat.reshape(3, 3)
    pose[:3, 3] = data.site(name).xpos
    return pose


def test_arm_joints_follow_the_published_chain(arm):
    model, _ = arm
    assert tuple(model.joint(i).name for i in range(model.njnt)) == robot.ARM_JOINTS
    for name, _, axis, limits in CHAIN:
        joint = model.joint(name)
        np.testing.assert_array_equal(joint.axis, np.eye(3)["xyz".index(axis)])
        if limits is None:
            assert not joint.limited[0]
        else:
            np.testing.assert_allclose(joint.range, limits)


def test_tool_frame_forward_kinematics_matches_the_published_chain(arm):
    model, data = arm
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = _random_joints(rng)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        expected = _published_tool_frame(q)
        actual = _site_pose(model, data, robot.TOOL_FRAME_SITE)
        assert np.linalg.norm(actual[:3, 3] - expected[:3, 3]) < 1e-3
        relative = actual[:3, :3].T @ expected[:3, :3]
        assert np.arccos(np.clip(0.5 * (np.trace(relative) - 1.0), -1.0, 1.0)) < 0.01


def test_zero_pose_reaches_straight_ahead(arm):
    model, data = arm
    data.qpos[:] = 0.0
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(
        data.site(robot.TOOL_FRAME_SITE).xpos, [-0.05 + 0.1 + 0.4 + 0.321 + 0.18, -0.188, 0.790675], atol=1e-9
    )


def test_masses_are_those_of_a_pr2_arm(arm):
    model, _ = arm
    mass = {model.body(i).name: model.body_mass[i] for i in range(model.nbody)}
    assert 5.5 < mass["r_upper_arm_link"] < 7.0
    assert 2.0 < mass["r_forearm_link"] < 3.0
    assert 20.0 < mass["r_shoulder_pan_link"] < 30.0
    assert np.all(model.body_inertia[1:] > 0.0)


def test_effort_limits_and_gravity_compensation(arm):
    model, data = arm
    limits = {model.actuator(i).name: model.actuator_forcerange[i, 1] for i in range(model.nu)}
    assert limits["r_shoulder_lift"] == 30.0 and limits["r_elbow_flex"] == 30.0
    assert limits["r_wrist_flex"] == 10.0 and limits["r_wrist_roll"] == 10.0
    # With the position targets at the current pose the compensated arm holds still.
    q = np.array([-0.5, 0.3, -1.0, -1.2, 0.5, -0.8, 0.2])
    data.qpos[:] = q
    data.qvel[:] = 0.0
    data.ctrl[:] = q
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, q, atol=1e-3)


def test_actuators_are_compliant(arm):
    model, data = arm
    # A 5 N push on the tool frame deflects the low-gain arm by millimetres, not micrometres.
    q = np.array([-0.5, 0.3, -1.0, -1.2, 0.5, -0.8, 0.2])
    data.qpos[:] = q
    data.qvel[:] = 0.0
    data.ctrl[:] = q
    mujoco.mj_forward(model, data)
    start = data.site(robot.TOOL_FRAME_SITE).xpos.copy()
    palm = model.body("r_gripper_palm_link").id
    for _ in range(1500):
        data.xfrc_applied[palm, :3] = [0.0, 0.0, -5.0]
        mujoco.mj_step(model, data)
    sag = start[2] - data.site(robot.TOOL_FRAME_SITE).xpos[2]
    assert 0.002 < sag < 0.2


def test_tool_loads_alone_with_the_sensor_frame_convention():
    model = mujoco.MjModel.from_xml_path(str(scene.TOOL_XML))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    sensor = data.site("sensor")
    np.testing.assert_allclose(sensor.xmat.reshape(3, 3), np.eye(3))
    centres = np.array([data.geom(f"electrode_{i}").xpos - sensor.xpos for i in range(6)])
    expected_xy = [[x, y] for y in (0.0275, -0.0275) for x in (-0.0425, 0.0, 0.0425)]
    np.testing.assert_allclose(centres[:, :2], expected_xy, atol=1e-9)
    # Electrodes sit on the sensing face: their lower faces at the sensor origin (z = 0).
    for i in range(6):
        half = model.geom(f"electrode_{i}").size
        np.testing.assert_allclose(half[:2], [0.015, 0.015])
        assert abs(centres[i, 2] - half[2]) < 1e-9
    plate = model.geom("sensor_plate")
    np.testing.assert_allclose(2 * plate.size[:2], [0.115, 0.085])
    assert model.sensor("ft_force").type[0] == mujoco.mjtSensor.mjSENS_FORCE
    assert model.sensor("ft_torque").type[0] == mujoco.mjtSensor.mjSENS_TORQUE


def test_the_arm_asset_carries_the_default_gain_set(arm):
    model, _ = arm
    gains = robot.ARM_GAINS[robot.DEFAULT_GAINS]
    order = [robot.ARM_JOINTS.index(model.joint(j).name) for j in model.actuator_trnid[:, 0]]
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], np.array(gains.p)[order])
    np.testing.assert_array_equal(-model.actuator_biasprm[:, 2], np.array(gains.d)[order])


def test_every_gain_set_names_its_source_and_rejects_bad_gains():
    for name, gains in robot.ARM_GAINS.items():
        assert gains.source and len(gains.p) == len(robot.ARM_JOINTS), name
    lab = robot.ARM_GAINS["lab"]
    with pytest.raises(ValueError, match="proportional"):
        robot.JointGains(p=(0.0,) * 7, d=lab.d, i=lab.i, i_clamp=lab.i_clamp, source="")
    with pytest.raises(ValueError, match="i_clamp"):
        robot.JointGains(p=lab.p, d=lab.d, i=lab.i, i_clamp=(1.0,) * 6, source="")
