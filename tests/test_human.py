"""Tests of capsim.world.human: people, poses, motions and labels."""

import math

import numpy as np
import pytest

from capsim.world.human import (
    EVALUATION_PARTICIPANTS,
    JOINT_BLEND,
    MOTION_PERIOD,
    PERSON_NAMES,
    POSTURES,
    Motion,
    Person,
    get_person,
    limb_capsules,
    posture_limb,
    sensor_label,
    transform_capsules,
)


def pose_matrix(R: np.ndarray, origin) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = origin
    return T


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def end_centre(capsules: np.ndarray) -> np.ndarray:
    return 0.5 * (capsules[-1, :3] + capsules[-1, 3:6])


def angle_between(a, b):
    return math.acos(min(1.0, np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)))


# ---------------------------------------------------------------- people


def test_people_table():
    assert PERSON_NAMES == (
        "training",
        "participant1",
        "participant2",
        "participant3",
        "participant4",
        "ood_small",
        "ood_large",
    )
    assert EVALUATION_PARTICIPANTS == ("participant1", "participant2", "participant3", "participant4")
    participants = [get_person(n) for n in EVALUATION_PARTICIPANTS]
    for p in participants:
        assert 0.57 - 1e-12 <= p.arm_length <= 0.59 + 1e-12
        assert 0.83 - 1e-12 <= p.leg_length <= 0.90 + 1e-12
    # two smaller and two larger builds
    small, large = participants[:2], participants[2:]
    assert max(p.forearm_radius for p in small) < min(p.forearm_radius for p in large)
    assert max(p.thigh_radius for p in small) < min(p.thigh_radius for p in large)
    # out-of-distribution people lie outside the participants in every dimension
    for field in ("upper_arm_length", "forearm_length", "forearm_radius", "thigh_length", "shin_radius"):
        values = [getattr(p, field) for p in participants]
        assert getattr(get_person("ood_small"), field) < min(values)
        assert getattr(get_person("ood_large"), field) > max(values)
    assert get_person("participant2").arm_length == pytest.approx(0.315 + 0.260)


def test_unknown_person_and_bad_person():
    with pytest.raises(ValueError, match="unknown person"):
        get_person("nobody")
    with pytest.raises(ValueError, match="forearm_radius"):
        Person("x", 0.3, 0.26, 0.15, 0.04, -0.03, 0.02, 0.4, 0.4, 0.15, 0.07, 0.05, 0.03)
    with pytest.raises(ValueError, match="thigh_length"):
        Person("x", 0.3, 0.26, 0.15, 0.04, 0.03, 0.02, math.nan, 0.4, 0.15, 0.07, 0.05, 0.03)


# ---------------------------------------------------------------- poses


def test_posture_limb():
    assert POSTURES == ("collection_arm", "collection_leg", "dressing", "bathing_arm", "bathing_leg")
    assert [posture_limb(p) for p in POSTURES] == ["arm", "leg", "arm", "arm", "leg"]
    with pytest.raises(ValueError, match="unknown posture"):
        posture_limb("yoga")
    with pytest.raises(ValueError, match="unknown posture"):
        limb_capsules("training", "yoga")
    with pytest.raises(ValueError, match="unknown person"):
        limb_capsules("nobody", "dressing")


@pytest.mark.parametrize("name", PERSON_NAMES)
@pytest.mark.parametrize("pose", POSTURES)
def test_capsule_chain(name, pose):
    person = get_person(name)
    caps = limb_capsules(person, pose)
    assert caps.shape == (3, 7)
    np.testing.assert_allclose(caps[0, :3], 0.0)  # root at the shoulder / hip
    np.testing.assert_array_equal(caps[:-1, 3:6], caps[1:, :3])  # shared joints
    lengths, radii = person.segments(posture_limb(pose))
    np.testing.assert_allclose(np.linalg.norm(caps[:, 3:6] - caps[:, :3], axis=1), lengths)
    np.testing.assert_array_equal(caps[:, 6], radii)
    # the proximal segment's horizontal direction is +x
    upper = caps[0, 3:6] - caps[0, :3]
    assert upper[0] > 0 and upper[1] == pytest.approx(0.0, abs=1e-15)


def test_pose_angles():
    p = get_person("participant3")
    d = {pose: limb_capsules(p, pose) for pose in POSTURES}

    def axis(caps, i):
        return caps[i, 3:6] - caps[i, :3]

    # collection: straight and horizontal
    for pose in ("collection_arm", "collection_leg"):
        np.testing.assert_allclose(d[pose][:2, [1, 2, 4, 5]], 0.0, atol=1e-15)
    # dressing: elbow bent 30 deg in the horizontal plane towards +y, straight wrist
    assert angle_between(axis(d["dressing"], 0), axis(d["dressing"], 1)) == pytest.approx(math.radians(30))
    np.testing.assert_allclose(d["dressing"][:, [2, 5]], 0.0, atol=1e-15)
    assert d["dressing"][1, 4] > 0
    assert angle_between(axis(d["dressing"], 1), axis(d["dressing"], 2)) == pytest.approx(0.0, abs=1e-7)
    # bathing arm: elbow 90 deg, forearm 60 deg below horizontal
    fore = axis(d["bathing_arm"], 1)
    assert angle_between(axis(d["bathing_arm"], 0), fore) == pytest.approx(math.pi / 2)
    assert math.asin(-fore[2] / np.linalg.norm(fore)) == pytest.approx(math.radians(60))
    # bathing leg: knee bent 30 deg, knee up, ankle level with the hip
    leg = d["bathing_leg"]
    assert angle_between(axis(leg, 0), axis(leg, 1)) == pytest.approx(math.radians(30))
    assert leg[0, 5] > 0.05
    assert leg[1, 5] == pytest.approx(0.0, abs=1e-12)
    # the foot points 60 deg up from the shin
    assert angle_between(axis(leg, 1), axis(leg, 2)) == pytest.approx(math.radians(60))
    assert axis(leg, 2)[2] > 0


# ---------------------------------------------------------------- motions


def test_motion_validation():
    with pytest.raises(ValueError, match="unknown motion kind"):
        Motion("circular")
    with pytest.raises(ValueError, match="amplitude"):
        Motion("vertical", amplitude=-0.1)
    with pytest.raises(ValueError, match="period"):
        Motion("vertical", period=0.0)
    with pytest.raises(ValueError, match="seed"):
        Motion("vertical", seed=-1)
    with pytest.raises(ValueError, match="finite"):
        limb_capsules("training", "dressing", t=math.nan)
    with pytest.raises(ValueError, match="arm postures only"):
        limb_capsules("training", "bathing_leg", 1.0, Motion("lateral"))
    with pytest.raises(ValueError, match="beyond the reach"):
        limb_capsules("training", "dressing", 1.0, Motion("vertical", amplitude=0.8))


def test_static_motion_is_the_pose():
    rest = limb_capsules("participant1", "dressing")
    np.testing.assert_array_equal(limb_capsules("participant1", "dressing", 7.3, Motion("static")), rest)
    np.testing.assert_array_equal(limb_capsules("participant1", "dressing", 7.3, None), rest)


def test_signal_bounded_smooth_and_seeded():
    m = Motion("vertical", period=10.0, seed=3)
    ts = np.arange(0.0, 60.0, 0.01)
    s = np.array([m.signal(t) for t in ts])
    assert m.signal(0.0) == 0.0 and m.signal(-1.0) == 0.0
    assert np.all(np.abs(s) <= 1.0)
    assert np.max(np.abs(s)) > 0.6  # it uses most of the range
    # C2: the second difference stays small (no kinks), also at the end of the ramp
    assert np.max(np.abs(np.diff(s, 2))) / 0.01**2 < 5.0
    # smooth start: s ~ t^3 near 0
    assert abs(m.signal(0.05)) < 1e-3
    assert [Motion("vertical", period=10.0, seed=3).signal(t) for t in (1.0, 7.0)] == [m.signal(1.0), m.signal(7.0)]
    assert Motion("vertical", period=10.0, seed=4).signal(7.0) != m.signal(7.0)
    # The default period is the sourced one, and halving the period doubles the speed.
    assert Motion("vertical").period == MOTION_PERIOD == 20.0
    slow = Motion("vertical", period=20.0, seed=3)
    assert slow.signal(14.0) == pytest.approx(m.signal(7.0))


def test_vertical_motion_tilts_the_arm():
    person, pose = get_person("participant2"), "dressing"
    rest = limb_capsules(person, pose)
    m = Motion("vertical", amplitude=0.2, seed=1)
    rise = []
    for t in np.arange(0.0, 40.0, 0.05):
        caps = limb_capsules(person, pose, t, m)
        # a rigid rotation about the shoulder's y axis: lengths and lateral positions kept
        np.testing.assert_allclose(caps[:, 1], rest[:, 1], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(caps[:, 3:6], axis=1), np.linalg.norm(rest[:, 3:6], axis=1))
        rise.append(end_centre(caps)[2] - end_centre(rest)[2])
        assert rise[-1] == pytest.approx(0.2 * m.signal(t), abs=1e-12)
    assert max(rise) > 0.1 and min(rise) < -0.1
    assert max(np.abs(rise)) <= 0.2 + 1e-12


def test_lateral_motion_moves_the_hand_sideways_and_bends_the_elbow():
    person, pose = get_person("participant4"), "dressing"
    rest = limb_capsules(person, pose)
    m = Motion("lateral", amplitude=0.2, seed=2)
    bends = []
    for t in np.arange(0.0, 40.0, 0.05):
        caps = limb_capsules(person, pose, t, m)
        np.testing.assert_allclose(caps[:, [2, 5]], 0.0, atol=1e-12)  # stays in the horizontal plane
        shift = end_centre(caps)[1] - end_centre(rest)[1]
        assert shift == pytest.approx(0.2 * m.signal(t), abs=1e-12)
        bends.append(angle_between(caps[0, 3:6] - caps[0, :3], caps[1, 3:6] - caps[1, :3]))
    # the elbow bend varies around 30 deg by up to 15 deg
    assert math.degrees(min(bends)) < 25 and math.degrees(max(bends)) > 35
    assert math.radians(15) - 1e-9 <= min(bends) and max(bends) <= math.radians(45) + 1e-9


def test_motion_is_deterministic():
    m = Motion("lateral", seed=11)
    a = limb_capsules("training", "dressing", 12.34, m)
    b = limb_capsules("training", "dressing", 12.34, Motion("lateral", seed=11))
    np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- transforms


def test_transform_capsules():
    caps = limb_capsules("training", "bathing_arm")
    T = pose_matrix(rot_z(0.7) @ rot_x(0.3), [0.4, -0.2, 1.1])
    out = transform_capsules(caps, T)
    np.testing.assert_allclose(out[:, :3], caps[:, :3] @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(out[:, 3:6], caps[:, 3:6] @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_array_equal(out[:, 6], caps[:, 6])
    np.testing.assert_allclose(transform_capsules(out, np.linalg.inv(T)), caps, atol=1e-15)
    batched = transform_capsules(np.stack([caps, caps]), T)
    assert batched.shape == (2, 3, 7)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        transform_capsules(caps, np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        transform_capsules(caps, np.full((4, 4), math.nan))
    not_rigid = {"scaled": np.diag([2.0, 1.0, 1.0, 1.0]), "mirrored": np.diag([1.0, -1.0, 1.0, 1.0]),
                 "sheared": T @ pose_matrix(np.array([[1.0, 1e-3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), [0, 0, 0]),
                 "projective": T + np.diag([0.0, 0.0, 0.0, 1e-6])}
    for name, matrix in not_rigid.items():
        with pytest.raises(ValueError, match="rigid"):
            transform_capsules(caps, matrix)
    rounded = T.copy()
    rounded[:3, :3] += 1e-8
    for name, matrix in {"rounded rotation": rounded, "last row within 1e-9": T + np.diag([0.0, 0.0, 0.0, 5e-10])}.items():
        np.testing.assert_allclose(transform_capsules(caps, matrix), out, atol=1e-6, err_msg=name)
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        transform_capsules(caps[:, :6], T)


# ---------------------------------------------------------------- labels


@pytest.fixture
def forearm_setup():
    """The training arm in the collection pose, placed in the world with a turn and an offset."""
    T_root = pose_matrix(rot_z(0.4), [0.3, -0.5, 0.8])
    caps = transform_capsules(limb_capsules("training", "collection_arm"), T_root)
    axis = T_root[:3, :3] @ np.array([1.0, 0.0, 0.0])
    lateral = T_root[:3, :3] @ np.array([0.0, 1.0, 0.0])
    person = get_person("training")
    forearm_middle = caps[1, :3] + 0.5 * person.forearm_length * axis
    R_aligned = np.column_stack([axis, lateral, [0.0, 0.0, 1.0]])  # facing down, x along the arm
    return caps, forearm_middle, R_aligned, person.forearm_radius


def test_label_straight_above_forearm(forearm_setup):
    caps, middle, R, radius = forearm_setup
    T = pose_matrix(R, middle + [0.0, 0.0, radius + 0.05])
    np.testing.assert_allclose(sensor_label(T, caps), [0.0, 0.05, 0.0, 0.0], atol=1e-15)
    # the sensor facing down but with x pointing back along the arm gives the same label
    T_back = pose_matrix(R @ rot_z(math.pi), middle + [0.0, 0.0, radius + 0.05])
    np.testing.assert_allclose(sensor_label(T_back, caps), [0.0, 0.05, 0.0, 0.0], atol=1e-15)


def test_label_axis_follows_the_travel_direction_past_90_degrees(forearm_setup):
    caps, middle, R, radius = forearm_setup
    above = middle + [0.0, 0.0, radius + 0.05]
    turned = pose_matrix(R @ rot_z(math.radians(100)), above)  # x 10 deg past square to the arm
    default = sensor_label(turned, caps)  # the axis flips to the sensor's side: -80 deg
    assert math.degrees(default[3]) == pytest.approx(-80.0)
    forward = sensor_label(turned, caps, forward=1)  # the arm's own direction: +100 deg
    assert math.degrees(forward[3]) == pytest.approx(100.0)
    np.testing.assert_allclose(sensor_label(turned, caps, forward=-1), default, atol=1e-12)
    # within 90 deg both rules agree
    near = pose_matrix(R @ rot_z(0.3), above)
    np.testing.assert_allclose(sensor_label(near, caps, forward=1), sensor_label(near, caps), atol=1e-15)
    with pytest.raises(ValueError, match="forward"):
        sensor_label(near, caps, forward=2)


def test_label_yaw_pitch_and_lateral(forearm_setup):
    caps, middle, R, radius = forearm_setup
    above = middle + [0.0, 0.0, radius + 0.05]
    # yaw: turning counter-clockwise (seen from above) by +0.2 rad gives theta_z = +0.2
    np.testing.assert_allclose(sensor_label(pose_matrix(R @ rot_z(0.2), above), caps), [0, 0.05, 0, 0.2], atol=1e-12)
    # pitch about the sensor's y by +0.3 rad (nose down) gives theta_y = +0.3; p_z is unchanged
    np.testing.assert_allclose(sensor_label(pose_matrix(R @ rot_y(0.3), above), caps), [0, 0.05, 0.3, 0], atol=1e-12)
    # both: the limb frame is the one in which the sensor has no roll
    both = sensor_label(pose_matrix(R @ rot_y(-0.25) @ rot_z(0.35), above), caps)
    np.testing.assert_allclose(both, [0, 0.05, -0.25, 0.35], atol=1e-12)
    # lateral offset along the limb's Y (= up x axis, to the left of the travel direction)
    left = R[:, 1]
    np.testing.assert_allclose(sensor_label(pose_matrix(R, above + 0.07 * left), caps), [0.07, 0.05, 0, 0], atol=1e-12)
    # moving along the axis changes nothing
    along = above + 0.04 * R[:, 0]
    np.testing.assert_allclose(sensor_label(pose_matrix(R, along), caps), [0.0, 0.05, 0.0, 0.0], atol=1e-12)


def test_label_is_invariant_to_rotation_about_the_limb_axis(forearm_setup):
    caps, middle, R, radius = forearm_setup
    T = pose_matrix(R @ rot_y(0.1) @ rot_z(-0.2), middle + [0.0, 0.0, radius + 0.08] + 0.03 * R[:, 1])
    # rotate the sensor about the limb's axis line by 0.5 rad: the label must not change
    M = R @ rot_x(0.5) @ R.T
    Q = pose_matrix(M, middle - M @ middle)
    np.testing.assert_allclose(sensor_label(Q @ T, caps), sensor_label(T, caps), atol=1e-12)


def test_label_continuous_across_the_elbow():
    """Sweep a downward-facing sensor from the forearm to the upper arm of the dressing pose,
    keeping 5 cm above the forearm's top: p_z ramps by the change of radius and theta_z turns
    through the 30 deg bend smoothly, within JOINT_BLEND of the elbow's bisecting plane."""
    person = get_person("participant3")
    caps = limb_capsules(person, "dressing")
    elbow = caps[0, 3:6]
    fore = (caps[1, 3:6] - elbow) / np.linalg.norm(caps[1, 3:6] - elbow)
    x_s = -fore  # travelling from the hand towards the shoulder
    R = np.column_stack([x_s, np.cross([0.0, 0.0, 1.0], x_s), [0.0, 0.0, 1.0]])
    height = person.forearm_radius + 0.05
    bisector = (np.array([1.0, 0.0, 0.0]) + fore) / np.linalg.norm(np.array([1.0, 0.0, 0.0]) + fore)
    labels, sigma = [], []
    for s in np.arange(-0.10, 0.10, 0.001):  # s < 0: over the forearm; s > 0: over the upper arm
        point = elbow - s * fore if s < 0 else elbow - [s, 0.0, 0.0]
        origin = point + [0.0, 0.0, height]
        labels.append(sensor_label(pose_matrix(R, origin), caps))
        sigma.append((origin - elbow) @ bisector)
    labels, sigma = np.array(labels), np.array(sigma)
    over_forearm, over_upper = sigma > JOINT_BLEND, sigma < -JOINT_BLEND  # n points distally
    np.testing.assert_allclose(labels[over_forearm], [[0.0, 0.05, 0.0, 0.0]] * over_forearm.sum(), atol=1e-12)
    np.testing.assert_allclose(labels[over_upper, 1], 0.05 + person.forearm_radius - person.upper_arm_radius)
    np.testing.assert_allclose(labels[over_upper, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(labels[over_upper, 3], math.radians(30))  # sensor still turned as the forearm
    steps = np.abs(np.diff(labels, axis=0))
    assert steps[:, 1].max() < 0.001  # no jump in p_z (radius step 9 mm spread over 6 cm)
    assert steps[:, 0].max() < 0.001
    assert steps[:, 3].max() < 0.02  # 30 deg turn spread over 2 * JOINT_BLEND
    assert np.all(np.diff(labels[:, 3]) >= -1e-12)  # theta_z turns monotonically


def test_label_bad_input(forearm_setup):
    caps, middle, R, radius = forearm_setup
    T = pose_matrix(R, middle + [0.0, 0.0, radius + 0.05])
    bad_T = T.copy()
    bad_T[0, 3] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        sensor_label(bad_T, caps)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        sensor_label(T[:3], caps)
    with pytest.raises(ValueError, match="rigid"):
        sensor_label(pose_matrix(2.0 * R, middle), caps)
    with pytest.raises(ValueError, match=r"\(M, 7\)"):
        sensor_label(T, caps[0])
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        sensor_label(T, caps[:, :5])
    with pytest.raises(ValueError, match="share their joint"):
        sensor_label(T, caps[[0, 2]])
    nan_caps = caps.copy()
    nan_caps[1, 6] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        sensor_label(T, nan_caps)
    with pytest.raises(ValueError, match="parallel"):
        sensor_label(pose_matrix(R @ rot_y(math.pi / 2), middle + [0.0, 0.0, 0.1]), caps)
