"""The scene: composition, the scripted limb, sensor-frame geometry, the F/T sensor, placement."""

import itertools

import mujoco
import numpy as np
import pytest

from capsim import geometry
from capsim.world import human, ik, robot, scene, traversal

HEIGHTS = (0.01, 0.05)


@pytest.fixture(scope="module")
def dressing() -> scene.Scene:
    return scene.build_scene("training", "dressing")


def _targets(capsules: np.ndarray, pose: str, height: float, samples: int) -> np.ndarray:
    limb = human.posture_limb(pose)
    if pose.startswith("collection"):
        return np.stack([traversal.location_pose(capsules, loc, height) for loc in traversal.LIMB_LOCATIONS[limb]])
    return traversal.traversal_poses(capsules, limb, height, samples)


def _arm_clearance(built: scene.Scene, q: np.ndarray) -> float:
    """Smallest distance (m) from the arm's links (not the tool) to the limb at configuration q."""
    model, data = built.model, mujoco.MjData(built.model)
    data.qpos[:] = q
    data.mocap_pos[:], data.mocap_quat[:] = built.data.mocap_pos, built.data.mocap_quat
    mujoco.mj_kinematics(model, data)
    links = [name for name in built.robot_geom_names if name not in scene.TOOL_GEOMS]
    return min(
        mujoco.mj_geomDistance(model, data, model.geom(link).id, model.geom(limb).id, 0.1, None)
        for link in links
        for limb in scene.LIMB_GEOMS
    )


def _follow(built: scene.Scene, targets: np.ndarray) -> None:
    """Inverse kinematics target after target, each from the last solution: a path the arm can
    follow, within the joint limits and with its links clear of the limb."""
    model = built.model
    limited = model.jnt_limited.astype(bool)
    q = built.data.qpos.copy()
    for target in targets:
        result = ik.solve_ik(model, target, q)
        assert result.converged, f"unreachable target at {target[:3, 3]}"
        assert result.position_error < 0.002 and result.rotation_error < 0.02
        qpos = result.q[model.jnt_qposadr[limited]]
        assert np.all(qpos >= model.jnt_range[limited, 0] - 1e-9)
        assert np.all(qpos <= model.jnt_range[limited, 1] + 1e-9)
        assert _arm_clearance(built, result.q) > 0.0
        q = result.q


@pytest.mark.parametrize("pose", human.POSTURES)
@pytest.mark.parametrize("person", human.PERSON_NAMES)
def test_the_arm_reaches_along_the_limb(person, pose):
    built = scene.build_scene(person, pose)
    capsules = built.limb_capsules_world()
    for height in HEIGHTS:
        _follow(built, _targets(capsules, pose, height, 3))


@pytest.mark.slow
@pytest.mark.parametrize("pose", human.POSTURES)
@pytest.mark.parametrize("person", human.PERSON_NAMES)
def test_the_arm_reaches_along_the_limb_exhaustively(person, pose):
    built = scene.build_scene(person, pose)
    capsules = built.limb_capsules_world()
    for height in np.linspace(0.01, 0.05, 5):
        _follow(built, _targets(capsules, pose, height, 25))


def test_the_arm_starts_above_the_hand_centre(dressing):
    start = traversal.start_pose(dressing.limb_capsules_world(), "dressing", 0.05)
    position_error, rotation_error = geometry.pose_error(dressing.sensor_pose(), start)
    assert position_error < 0.002 and rotation_error < 0.02
    np.testing.assert_allclose(dressing.label(), [0.0, 0.05, 0.0, 0.0], atol=2e-3)
    hand = dressing.capsules_in_sensor_frame()[2]
    centre = 0.5 * (hand[:3] + hand[3:6])
    radius = dressing.person.hand_radius
    np.testing.assert_allclose(centre, [0.0, 0.0, -(0.05 + radius)], atol=2e-3)
    # The hand runs along the sensor's x axis, from the fingers (-x) to the wrist (+x).
    assert hand[3] - hand[0] < -0.1


def test_composition(dressing):
    model = dressing.model
    assert model.opt.timestep <= 0.002
    assert dressing.arm_joint_names == robot.ARM_JOINTS
    assert model.nu == len(robot.ARM_JOINTS)
    for name in scene.LIMB_GEOMS:
        assert model.body_mocapid[model.geom(name).bodyid[0]] >= 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, scene.SLEEVE_SITE) >= 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "washcloth") == -1
    bathing = scene.build_scene("training", "bathing_leg")
    assert mujoco.mj_name2id(bathing.model, mujoco.mjtObj.mjOBJ_BODY, "washcloth") >= 0
    assert mujoco.mj_name2id(bathing.model, mujoco.mjtObj.mjOBJ_SITE, scene.SLEEVE_SITE) == -1
    bare = scene.build_scene("training", "collection_arm")
    assert bare.cover == "none" and bare.model.nq == len(robot.ARM_JOINTS)


def test_limbs_collide_with_the_tool_but_not_with_each_other(dressing):
    model = dressing.model

    def collide(a: str, b: str) -> bool:
        ga, gb = model.geom(a).id, model.geom(b).id
        return bool(
            model.geom_contype[ga] & model.geom_conaffinity[gb] or model.geom_contype[gb] & model.geom_conaffinity[ga]
        )

    for limb, part in itertools.product(scene.LIMB_GEOMS, scene.TOOL_GEOMS + ("r_forearm",)):
        assert collide(limb, part)
    assert not collide("limb_0", "limb_1")
    assert not collide("sensor_plate", "r_forearm")
    assert not collide("limb_0", "sleeve_0")


def test_the_limb_follows_its_script():
    motion = human.Motion("vertical", amplitude=0.2, period=4.0, seed=3)
    built = scene.build_scene("participant2", "dressing", motion=motion)
    for t in (0.0, 1.3, 2.9):
        built.set_time(t)
        expected = human.transform_capsules(
            human.limb_capsules("participant2", "dressing", t, motion), built.limb_root
        )
        np.testing.assert_allclose(built.limb_capsules_world(), expected)
        for name, capsule in zip(scene.LIMB_GEOMS, expected):
            geom = built.data.geom(name)
            axis = geom.xmat.reshape(3, 3)[:, 2]
            half = built.model.geom(name).size[1]
            np.testing.assert_allclose(geom.xpos, 0.5 * (capsule[:3] + capsule[3:6]), atol=1e-9)
            np.testing.assert_allclose(geom.xpos + half * axis, capsule[3:6], atol=1e-9)
    # Stepping the physics moves the limb with simulated time.
    built.set_time(1.0)
    built.step(50)
    assert built.time == pytest.approx(1.1)
    expected = human.transform_capsules(human.limb_capsules("participant2", "dressing", 1.1, motion), built.limb_root)
    np.testing.assert_allclose(built.data.geom("limb_2").xpos, 0.5 * (expected[2, :3] + expected[2, 3:6]), atol=1e-9)
    # The capsules handed out are the caller's own: changing them changes nothing in the scene.
    handed = built.limb_capsules_world()
    handed[:] = 0.0
    np.testing.assert_array_equal(built.limb_capsules_world(), expected)
    np.testing.assert_array_equal(built.limb_capsules_world(0.4), human.transform_capsules(
        human.limb_capsules("participant2", "dressing", 0.4, motion), built.limb_root))
    # A script that stretched a segment would leave the rigid capsules behind: it is refused.
    stretched = built.limb_capsules_world()
    stretched[1, 3:6] += 1e-3 * (stretched[1, 3:6] - stretched[1, :3])
    built.limb_capsules_world = lambda t=None: stretched.copy()
    with pytest.raises(ValueError, match="segment lengths changed"):
        built.set_time(1.2)


def test_placement_runs_the_traversal_along_the_heading():
    person = human.get_person("participant3")
    for pose, placement in scene.PLACEMENTS.items():
        limb = human.posture_limb(pose)
        capsules = human.transform_capsules(
            human.limb_capsules(person, pose), scene.limb_root_transform(person, pose)
        )
        points = np.array(
            [
                capsules[i, :3] + f * (capsules[i, 3:6] - capsules[i, :3])
                for i, start, end in traversal.TRAVERSALS[limb]
                for f in (start, end)
            ]
        )
        travel = points[-1] - points[0]
        assert np.arctan2(travel[1], travel[0]) == pytest.approx(placement.heading, abs=1e-9)
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        np.testing.assert_allclose(centre, placement.centre, atol=1e-9)


def test_surface_pose_follows_the_sensor_convention():
    capsule = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.04])
    pose = traversal.surface_pose(capsule, 0.5, 0.05, -1.0)
    np.testing.assert_allclose(pose[:3, 3], [0.15, 0.0, 0.09])
    np.testing.assert_allclose(pose[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    tilted = np.array([0.0, 0.0, 0.0, 0.3, 0.0, -0.3, 0.04])
    pose = traversal.surface_pose(tilted, 0.0, 0.0, 1.0)
    np.testing.assert_allclose(pose[:3, 0], [np.sqrt(0.5), 0.0, -np.sqrt(0.5)])
    np.testing.assert_allclose(pose[:3, 2], [np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    # The arm's traversal runs hand -> wrist -> elbow -> shoulder and visits each joint twice,
    # aligned first with the distal then with the proximal segment.
    arm = np.array([capsule, [0.3, 0.0, 0.0, 0.6, 0.1, 0.0, 0.03], [0.6, 0.1, 0.0, 0.7, 0.1, 0.0, 0.02]])
    path = traversal.traversal_poses(arm, "arm", 0.05, 4)
    assert path.shape == (12, 4, 4)
    np.testing.assert_allclose(path[0, :3, 3], [0.65, 0.1, 0.07], atol=1e-12)
    np.testing.assert_allclose(path[3, :3, 3], [0.6, 0.1, 0.07], atol=1e-12)
    np.testing.assert_allclose(path[4, :3, 3], [0.6, 0.1, 0.08], atol=1e-12)
    np.testing.assert_allclose(path[4, :3, 0], -np.array([0.3, 0.1, 0.0]) / np.hypot(0.3, 0.1), atol=1e-12)
    np.testing.assert_allclose(path[-1, :3, 3], [0.0, 0.0, 0.09], atol=1e-12)


def test_traversal_pose_walks_the_traversal_by_distance():
    arm = np.array(
        [
            [0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.04],
            [0.3, 0.0, 0.0, 0.6, 0.4, 0.0, 0.03],
            [0.6, 0.4, 0.0, 0.7, 0.4, 0.0, 0.02],
        ]
    )
    assert traversal.traversal_length(arm, "arm") == pytest.approx(0.05 + 0.5 + 0.3)
    path = traversal.traversal_poses(arm, "arm", 0.05, 2)
    np.testing.assert_allclose(traversal.traversal_pose(arm, "arm", 0.0, 0.05), path[0], atol=1e-12)
    np.testing.assert_allclose(traversal.traversal_pose(arm, "arm", 0.05, 0.05), path[1], atol=1e-12)
    np.testing.assert_allclose(traversal.traversal_pose(arm, "arm", 0.85, 0.05), path[-1], atol=1e-12)
    np.testing.assert_allclose(traversal.traversal_pose(arm, "arm", 2.0, 0.05), path[-1], atol=1e-12)
    along_forearm = traversal.traversal_pose(arm, "arm", 0.05 + 0.25, 0.05)
    np.testing.assert_allclose(along_forearm[:3, 3], [0.45, 0.2, 0.08], atol=1e-12)
    np.testing.assert_allclose(along_forearm[:3, 0], [-0.6, -0.8, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="distance"):
        traversal.traversal_pose(arm, "arm", float("nan"), 0.05)


def test_ft_sensor_reads_the_push_on_the_tool_not_its_weight():
    built = scene.build_scene("training", "collection_arm")
    built.step(100)
    np.testing.assert_allclose(built.ft_force(), 0.0, atol=0.02)
    np.testing.assert_allclose(built.ft_torque(), 0.0, atol=0.005)
    # 4 N up on the plate at the sensor origin reads +4 N along the world's z, in sensor axes.
    body = built.model.site(robot.SENSOR_SITE).bodyid[0]
    push = np.array([0.0, 0.0, 4.0])
    for _ in range(1000):
        lever = built.data.site(robot.SENSOR_SITE).xpos - built.data.xipos[body]
        built.data.xfrc_applied[body] = np.concatenate([push, np.cross(lever, push)])
        built.step()
    rotation = built.sensor_pose()[:3, :3]
    np.testing.assert_allclose(built.ft_force(), rotation.T @ push, atol=0.05)
    lever = built.data.site(robot.SENSOR_SITE).xpos - built.data.site(robot.FT_SITE).xpos
    np.testing.assert_allclose(built.ft_torque(), rotation.T @ np.cross(lever, push), atol=0.01)


# The washcloth's stiffness, deflection and F/T reading: tests/test_washcloth.py.


def test_the_sleeve_ends_up_around_the_upper_arm():
    built = scene.build_scene("training", "dressing")
    assert not built.sleeve_encircles(0)
    end = traversal.traversal_poses(built.limb_capsules_world(), "arm", 0.05, 2)[-1]
    built.set_joint_positions(ik.solve_ik(built.model, end).q[built.arm_qpos_index])
    assert built.sleeve_encircles(0) and not built.sleeve_encircles(2)
    high = end.copy()
    high[2, 3] += 0.25
    built.set_joint_positions(ik.solve_ik(built.model, high).q[built.arm_qpos_index])
    assert not built.sleeve_encircles(0)
    with pytest.raises(ValueError, match="capsule_index"):
        built.sleeve_encircles(3)
    with pytest.raises(ValueError, match="no gown sleeve"):
        scene.build_scene("training", "bathing_arm").sleeve_encircles(0)


def test_bad_input_is_refused(dressing):
    with pytest.raises(ValueError, match="unknown person"):
        scene.build_scene("nobody", "dressing")
    with pytest.raises(ValueError, match="unknown posture"):
        scene.build_scene("training", "cartwheel")
    with pytest.raises(ValueError, match="unknown cover"):
        scene.build_scene("training", "dressing", cover="towel")
    with pytest.raises(ValueError, match="torso_lift"):
        scene.build_scene("training", "dressing", torso_lift=0.5)
    with pytest.raises(ValueError, match="torso_lift"):
        scene.build_scene("training", "dressing", torso_lift=float("nan"))
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.8]
    with pytest.raises(ValueError, match="cannot reach"):
        scene.build_scene("training", "dressing", limb_root=far)
    with pytest.raises(ValueError, match="limb_root"):
        scene.build_scene("training", "dressing", limb_root=np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="lateral motion"):
        scene.build_scene("training", "bathing_leg", motion=human.Motion("lateral"))
    with pytest.raises(ValueError, match="joint positions"):
        dressing.set_joint_positions(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        dressing.set_time(float("nan"))
    with pytest.raises(ValueError, match="vertical"):
        traversal.surface_pose(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.04]), 0.5, 0.05, 1.0)
    with pytest.raises(ValueError, match="unknown location"):
        traversal.location_pose(dressing.limb_capsules_world(), "elbow", 0.05)
    with pytest.raises(ValueError, match="shape"):
        traversal.traversal_poses(np.zeros((3, 6)), "arm", 0.05)
