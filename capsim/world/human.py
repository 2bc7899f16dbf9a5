"""People, limb postures, scripted limb motions and the label of a sensor pose relative to a limb.

A limb is three capsules ordered proximal -> distal: upper arm, forearm, hand (arm) or thigh,
shin, foot (leg). Capsules are rows [x0, y0, z0, x1, y1, z1, radius] in metres; consecutive
capsules share their joint point (shoulder -> elbow -> wrist -> hand end, hip -> knee -> ankle ->
foot end).

`limb_capsules` returns a limb in its *root frame*: origin at the shoulder (arm) or hip (leg)
joint centre, z up, x horizontal along the proximal segment (upper arm or thigh) in the posture
before any motion, y = z cross x. Bends of the elbow turn the forearm towards +y: for a right
arm held out to the side that is forwards, for one held out in front it is towards the body's
midline. The scene places the root in the world with a 4 x 4 transform (`transform_capsules`).

Poses (angles from the paper's Sec. IV; the rest is our reading of its photographs):

=============== ===========================================================================
collection_arm  straight arm, horizontal along +x (resting on an armrest).
collection_leg  straight leg, horizontal along +x (resting on a footstool).
dressing        upper arm horizontal along +x; elbow bent 30 deg in the horizontal plane
                (forearm and hand heading 30 deg towards +y).
bathing_arm     upper arm horizontal along +x; elbow bent 90 deg; forearm and hand tilted
                60 deg below horizontal, their horizontal part along +y.
bathing_leg     knee bent 30 deg in the vertical plane, knee up: the thigh rises and the shin
                falls so that the ankle is level with the hip (heel on a footstool at the
                height of the collection posture).
=============== ===========================================================================

In every posture the hand continues the forearm (straight wrist) and the foot points 60 deg up
from the shin (a relaxed ankle, 30 deg plantar flexion from neutral).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property, lru_cache

import numpy as np

__all__ = [
    "BATHING_FOREARM_TILT",
    "BATHING_KNEE_BEND",
    "DRESSING_ELBOW_BEND",
    "ELBOW_SWING",
    "EVALUATION_PARTICIPANTS",
    "FOOT_ELEVATION",
    "JOINT_BLEND",
    "MOTION_AMPLITUDE",
    "MOTION_KINDS",
    "MOTION_PERIOD",
    "PERSON_NAMES",
    "POSTURES",
    "Motion",
    "Person",
    "get_person",
    "limb_capsules",
    "posture_limb",
    "sensor_label",
    "transform_capsules",
]


@dataclass(frozen=True)
class Person:
    """A person's arm and leg as capsules (metres).

    Lengths are capsule axis lengths between joint centres; for the hand and the foot, from the
    wrist or ankle to the centre of the distal cap, so the hand reaches `hand_length +
    hand_radius` beyond the wrist. Arm length is shoulder to wrist (`arm_length`), leg length is
    hip to ankle (`leg_length`), both between joint centres.
    """

    name: str
    upper_arm_length: float
    forearm_length: float
    hand_length: float
    upper_arm_radius: float
    forearm_radius: float
    hand_radius: float
    thigh_length: float
    shin_length: float
    foot_length: float
    thigh_radius: float
    shin_radius: float
    foot_radius: float

    def __post_init__(self) -> None:
        for f in fields(self)[1:]:
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Person {self.name!r}: {f.name} must be a positive number, got {value!r}")

    @property
    def arm_length(self) -> float:
        """Shoulder to wrist joint centre (m)."""
        return self.upper_arm_length + self.forearm_length

    @property
    def leg_length(self) -> float:
        """Hip to ankle joint centre (m)."""
        return self.thigh_length + self.shin_length

    def segments(self, limb: str) -> tuple[np.ndarray, np.ndarray]:
        """Lengths (3,) and radii (3,) of the "arm" or "leg", proximal -> distal."""
        if limb == "arm":
            return (
                np.array([self.upper_arm_length, self.forearm_length, self.hand_length]),
                np.array([self.upper_arm_radius, self.forearm_radius, self.hand_radius]),
            )
        if limb == "leg":
            return (
                np.array([self.thigh_length, self.shin_length, self.foot_length]),
                np.array([self.thigh_radius, self.shin_radius, self.foot_radius]),
            )
        raise ValueError(f"unknown limb {limb!r}; expected 'arm' or 'leg'")


# The people. The evaluation participants match the paper (arm length 57-59 cm, leg length
# 83-90 cm, read as shoulder to wrist and hip to ankle); participant1-2 are the two smaller builds
# and participant3-4 the two larger. Arm and leg length are split roughly as adult anthropometry
# splits them (upper arm ~55 % of shoulder-to-wrist, thigh ~52 % of hip-to-ankle; cf. ANSUR II,
# Gordon et al., "2012 Anthropometric Survey of U.S. Army Personnel", NATICK/TR-15/007). Radii sit
# between Assistive Gym's capsule arms (upper arm / forearm radius 0.043 / 0.033 m male, 0.0355 /
# 0.027 m female) and circumference / (2 pi) of the mean girth along each segment (the average of
# its proximal and distal girths: mid-arm and elbow, forearm and wrist, thigh and knee, calf and
# ankle; hand and foot from breadth and thickness); the smaller builds near the female values,
# the larger near the male. The training subject is a mid-size build; ood_small and ood_large lie
# outside the participants' range in every dimension.
_PEOPLE: dict[str, Person] = {
    p.name: p
    for p in (
        #      name            upper  fore   hand   r_ua   r_fa   r_h    thigh  shin   foot   r_th   r_sh   r_ft
        Person("training",     0.320, 0.265, 0.160, 0.040, 0.032, 0.025, 0.450, 0.420, 0.170, 0.075, 0.050, 0.035),
        Person("participant1", 0.310, 0.260, 0.150, 0.036, 0.028, 0.023, 0.430, 0.400, 0.160, 0.068, 0.045, 0.032),
        Person("participant2", 0.315, 0.260, 0.155, 0.037, 0.029, 0.024, 0.445, 0.405, 0.165, 0.070, 0.047, 0.033),
        Person("participant3", 0.320, 0.265, 0.165, 0.043, 0.034, 0.027, 0.460, 0.420, 0.175, 0.080, 0.053, 0.037),
        Person("participant4", 0.325, 0.265, 0.170, 0.045, 0.036, 0.028, 0.470, 0.430, 0.180, 0.083, 0.055, 0.038),
        Person("ood_small",    0.270, 0.220, 0.130, 0.030, 0.024, 0.020, 0.380, 0.340, 0.140, 0.058, 0.038, 0.028),
        Person("ood_large",    0.360, 0.300, 0.190, 0.055, 0.045, 0.032, 0.520, 0.480, 0.200, 0.100, 0.065, 0.045),
    )
}  # fmt: skip

PERSON_NAMES: tuple[str, ...] = tuple(_PEOPLE)
EVALUATION_PARTICIPANTS: tuple[str, ...] = ("participant1", "participant2", "participant3", "participant4")


def get_person(name: str) -> Person:
    """The person called `name` (one of `PERSON_NAMES`)."""
    try:
        return _PEOPLE[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown person {name!r}; expected one of {', '.join(PERSON_NAMES)}") from None


_POSTURE_LIMBS = {
    "collection_arm": "arm",
    "collection_leg": "leg",
    "dressing": "arm",
    "bathing_arm": "arm",
    "bathing_leg": "leg",
}
POSTURES: tuple[str, ...] = tuple(_POSTURE_LIMBS)

DRESSING_ELBOW_BEND = math.radians(30.0)
BATHING_FOREARM_TILT = math.radians(60.0)  # below horizontal; the elbow is bent 90 deg
BATHING_KNEE_BEND = math.radians(30.0)
FOOT_ELEVATION = math.radians(60.0)  # of the foot's axis above the shin's


def posture_limb(posture: str) -> str:
    """The limb ("arm" or "leg") that `posture` (one of `POSTURES`) positions."""
    try:
        return _POSTURE_LIMBS[posture]
    except (KeyError, TypeError):
        raise ValueError(f"unknown posture {posture!r}; expected one of {', '.join(POSTURES)}") from None


def _direction(elevation: float, heading: float = 0.0) -> np.ndarray:
    """Unit vector `elevation` above the horizontal plane, `heading` from +x towards +y."""
    return np.array(
        [math.cos(elevation) * math.cos(heading), math.cos(elevation) * math.sin(heading), math.sin(elevation)]
    )


@lru_cache(maxsize=128)
def _rest_joints(person: Person, posture: str) -> np.ndarray:
    """Joint points (4, 3) of the limb in `posture` before any motion, in the limb root frame
    (cached, read-only)."""
    lengths, _ = person.segments(posture_limb(posture))
    if posture == "collection_arm":
        elevations, headings = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    elif posture == "dressing":
        elevations, headings = (0.0, 0.0, 0.0), (0.0, DRESSING_ELBOW_BEND, DRESSING_ELBOW_BEND)
    elif posture == "bathing_arm":
        down = -BATHING_FOREARM_TILT
        elevations, headings = (0.0, down, down), (0.0, math.pi / 2, math.pi / 2)
    elif posture == "collection_leg":
        elevations, headings = (0.0, 0.0, FOOT_ELEVATION), (0.0, 0.0, 0.0)
    else:  # bathing_leg: thigh_length sin(rise) = shin_length sin(bend - rise) puts the ankle at hip height
        thigh, shin = lengths[0], lengths[1]
        rise = math.atan2(shin * math.sin(BATHING_KNEE_BEND), thigh + shin * math.cos(BATHING_KNEE_BEND))
        shin_elevation = rise - BATHING_KNEE_BEND
        elevations, headings = (rise, shin_elevation, shin_elevation + FOOT_ELEVATION), (0.0, 0.0, 0.0)
    directions = np.array([_direction(e, h) for e, h in zip(elevations, headings)])
    joints = np.vstack([np.zeros(3), np.cumsum(lengths[:, None] * directions, axis=0)])
    joints.flags.writeable = False
    return joints


MOTION_KINDS: tuple[str, ...] = ("static", "vertical", "lateral")
MOTION_AMPLITUDE = 0.20
"""Largest displacement (m) of the hand centre: the paper's bound ("their hand remained within
20 cm above or below the starting pose"; the same for the lateral shifts)."""
MOTION_PERIOD = 20.0
"""Period (s) of the motion's main sinusoid. The paper gives no speed: only the 20 cm bound,
participants instructed to tilt (or shift) the arm during the traverse, and the traverse itself
(hand to shoulder, ~0.6-0.7 m at 2 cm/s: 30-35 s), over which its representative trial rises and
lowers. We take one to two deliberate up-and-down excursions per traverse: a 20 s main period
(1.5-1.75 cycles), which moves the hand at 7-9 cm/s at its fastest and 3.2 cm/s on average
(participant1, 16 seeded motions), 4 times the robot's advance at the peak. An assumption, not a
measurement; `experiments/results/dressing_sweeps.md` reports success against this speed from a
40 s period (peak 2.4-4.5 cm/s) down to 10 s (peak 15-21 cm/s, the speed before this default)."""
ELBOW_SWING = math.radians(15.0)  # the elbow bend varies by up to this much in lateral motion


def _smootherstep(x: np.ndarray | float) -> np.ndarray | float:
    """0 for x <= 0, 1 for x >= 1, C2 in between (6x^5 - 15x^4 + 10x^3)."""
    x = min(max(x, 0.0), 1.0) if isinstance(x, float) else np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@dataclass(frozen=True)
class Motion:
    """A smooth (C2), seeded, scripted motion of a limb; a pure function of time and seed.

    - "static": the limb holds its posture.
    - "vertical": the whole limb tilts about the root (shoulder or hip) so that the hand (foot)
      centre moves up and down by `amplitude * signal(t)`.
    - "lateral" (arm postures only): the elbow bend changes by `ELBOW_SWING * signal(t)` (more bend
      as the hand moves towards +y) about the vertical through the elbow, and the arm turns about
      the vertical through the shoulder so that the hand centre moves sideways (along y) by
      `amplitude * signal(t)`.

    `signal(t)` stays within [-1, 1]: a seeded sum of three sinusoids (one at 1 / `period`, two
    weaker at about 2x and 3x that frequency) normalised by the sum of their amplitudes, faded in
    over the first half period with a C2 ramp, so the limb starts at rest in its posture at t = 0.

    Fields: `kind` (one of `MOTION_KINDS`), `amplitude` (m, the largest displacement of the hand
    centre), `period` (s, of the main sinusoid), `seed` (chooses the weaker sinusoids and phases).
    """

    kind: str = "static"
    amplitude: float = MOTION_AMPLITUDE
    period: float = MOTION_PERIOD
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in MOTION_KINDS:
            raise ValueError(f"unknown motion kind {self.kind!r}; expected one of {', '.join(MOTION_KINDS)}")
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0):
            raise ValueError(f"motion amplitude must be a non-negative number of metres, got {self.amplitude!r}")
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"motion period must be a positive number of seconds, got {self.period!r}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"motion seed must be a non-negative integer, got {self.seed!r}")

    @cached_property
    def _waves(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Amplitudes, frequencies (Hz) and phases of the three sinusoids."""
        rng = np.random.default_rng(self.seed)
        amplitudes = np.array([1.0, *rng.uniform(0.1, 0.3, size=2)])
        frequencies = np.array([1.0, *rng.uniform([1.5, 2.5], [2.5, 3.5])]) / self.period
        phases = rng.uniform(0.0, 2.0 * math.pi, size=3)
        return amplitudes, frequencies, phases

    def signal(self, t: float) -> float:
        """Normalised displacement in [-1, 1] at time `t` (s); 0 for t <= 0 and for "static"."""
        t = _finite_time(t)
        if self.kind == "static":
            return 0.0
        amplitudes, frequencies, phases = self._waves
        waves = amplitudes @ np.sin(2.0 * math.pi * frequencies * t + phases) / amplitudes.sum()
        return float(_smootherstep(t / (0.5 * self.period)) * waves)


def _finite_time(t: float) -> float:
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"time must be a number of seconds, got {t!r}") from None
    if not math.isfinite(t):
        raise ValueError(f"time must be finite, got {t}")
    return t


def _rotate_about_z(points: np.ndarray, angle: float, centre: np.ndarray) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    d = points - centre
    out = np.empty_like(d)
    out[:, 0], out[:, 1], out[:, 2] = c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]
    return out + centre


def _end_centre(joints: np.ndarray) -> np.ndarray:
    """Centre of the distal (hand or foot) capsule's axis."""
    return 0.5 * (joints[-2] + joints[-1])


def _tilted(joints: np.ndarray, rise: float, amplitude: float) -> np.ndarray:
    """The limb tilted about the root's y axis so that the end centre rises by `rise`."""
    end = _end_centre(joints)
    reach = math.hypot(end[0], end[2])
    if abs(end[2]) + amplitude > reach:
        raise ValueError(f"vertical motion of {amplitude} m is beyond the reach of this limb ({reach:.3f} m)")
    angle = math.asin((end[2] + rise) / reach) - math.atan2(end[2], end[0])
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = joints.T
    out = np.empty_like(joints)
    out[:, 0], out[:, 1], out[:, 2] = c * x - s * z, y, s * x + c * z
    return out


@lru_cache(maxsize=128)
def _swing_reach(person: Person, posture: str) -> float:
    """How far (m) from the root the hand centre stays, horizontally, at either end of the elbow swing."""
    joints = _rest_joints(person, posture)
    return min(math.hypot(*_end_centre(_rotate_about_z(joints, b, joints[1]))[:2]) for b in (-ELBOW_SWING, ELBOW_SWING))


def _swung(joints: np.ndarray, shift: float, bend: float, amplitude: float, reach: float) -> np.ndarray:
    """The arm with the elbow bend changed by `bend`, turned about the root so that the end centre
    moves sideways by `shift`; `reach` is `_swing_reach` of the arm."""
    rest = _end_centre(joints)[1]
    if abs(rest) + amplitude > reach:
        raise ValueError(f"lateral motion of {amplitude} m is beyond the reach of this arm ({reach:.3f} m)")
    bent = joints.copy()
    bent[2:] = _rotate_about_z(joints[2:], bend, joints[1])
    end = _end_centre(bent)
    turn = math.asin((rest + shift) / math.hypot(end[0], end[1])) - math.atan2(end[1], end[0])
    return _rotate_about_z(bent, turn, np.zeros(3))


def limb_capsules(person: Person | str, posture: str, t: float = 0.0, motion: Motion | None = None) -> np.ndarray:
    """The limb's capsules (3, 7) at time `t` (s) in the limb root frame (see the module docstring).

    `person` is a `Person` or a name from `PERSON_NAMES`; `motion` None means static. Raises
    ValueError for an unknown person or posture, a non-finite time, a lateral motion of a leg, or a
    motion amplitude beyond the limb's reach.
    """
    if not isinstance(person, Person):
        person = get_person(person)
    limb = posture_limb(posture)
    t = _finite_time(t)
    joints = _rest_joints(person, posture)
    if motion is not None and motion.kind != "static":
        s = motion.signal(t)
        if motion.kind == "vertical":
            joints = _tilted(joints, motion.amplitude * s, motion.amplitude)
        elif limb == "arm":
            joints = _swung(joints, motion.amplitude * s, ELBOW_SWING * s, motion.amplitude, _swing_reach(person, posture))
        else:
            raise ValueError(f"lateral motion is defined for arm postures only, not {posture!r}")
    _, radii = person.segments(limb)
    capsules = np.empty((len(joints) - 1, 7))
    capsules[:, :3], capsules[:, 3:6], capsules[:, 6] = joints[:-1], joints[1:], radii
    return capsules


def _rigid_transform(T: np.ndarray) -> np.ndarray:
    """`T` as a validated 4 x 4 rigid transform (rotation and translation)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"transform must have shape (4, 4), got {T.shape}")
    rows = T.tolist()  # checked in plain floats: for one 4 x 4 they are faster than numpy's calls
    if not all(math.isfinite(v) for row in rows for v in row):
        raise ValueError("transform contains NaN or infinite values")
    x, y, z = zip(*(row[:3] for row in rows[:3]))  # the rotation's columns
    gram = [(x, x, 1.0), (y, y, 1.0), (z, z, 1.0), (x, y, 0.0), (x, z, 0.0), (y, z, 0.0)]
    det = x[0] * (y[1] * z[2] - y[2] * z[1]) + x[1] * (y[2] * z[0] - y[0] * z[2]) + x[2] * (y[0] * z[1] - y[1] * z[0])
    if (max(abs(v - w) for v, w in zip(rows[3], (0.0, 0.0, 0.0, 1.0))) > 1e-9 or det <= 0
            or max(abs(sum(p * q for p, q in zip(a, b)) - target) for a, b, target in gram) > 1e-6):
        raise ValueError("transform is not rigid: need an orthonormal rotation (det +1) and last row [0, 0, 0, 1]")
    return T


def _capsule_array(capsules: np.ndarray) -> np.ndarray:
    capsules = np.asarray(capsules, dtype=float)
    if capsules.ndim < 1 or capsules.shape[-1] != 7:
        raise ValueError(f"capsules must have shape (..., 7), got {capsules.shape}")
    if not np.all(np.isfinite(capsules)):
        raise ValueError("capsules contain NaN or infinite values")
    return capsules


def transform_capsules(capsules: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Capsules (..., 7) with both endpoints mapped by the rigid 4 x 4 transform `T`; radii kept."""
    capsules = _capsule_array(capsules)
    T = _rigid_transform(T)
    out = capsules.copy()
    for i in (0, 3):
        out[..., i : i + 3] = capsules[..., i : i + 3] @ T[:3, :3].T + T[:3, 3]
    return out


JOINT_BLEND = 0.03  # half-width (m) of the zone about a joint where the label blends between segments


def _capsule_label(origin: np.ndarray, R: np.ndarray, start: np.ndarray, axis: np.ndarray, radius: float,
                   forward: int | None) -> np.ndarray:
    """Label of the sensor (origin, rotation R) relative to one capsule's infinite axis line."""
    x_s, z_s = R[:, 0], R[:, 2]
    if forward is None:
        X = axis if axis @ x_s >= 0 else -axis
    else:
        X = forward * axis
    Z = z_s - (z_s @ X) * X
    norm = math.sqrt(Z @ Z)
    if norm < 1e-9:
        raise ValueError("the sensor normal is parallel to the limb axis; the label is undefined there")
    Z /= norm
    Y = np.array([Z[1] * X[2] - Z[2] * X[1], Z[2] * X[0] - Z[0] * X[2], Z[0] * X[1] - Z[1] * X[0]])
    offset = origin - start
    axis_in_sensor = R.T @ X
    return np.array(
        [
            offset @ Y,
            offset @ Z - radius,
            math.asin(min(1.0, max(-1.0, axis_in_sensor[2]))),
            math.atan2(-axis_in_sensor[1], axis_in_sensor[0]),
        ]
    )


def sensor_label(T_world_sensor: np.ndarray, capsules_world: np.ndarray, forward: int | None = None) -> np.ndarray:
    """Label y = (p_y, p_z, theta_y, theta_z) (m, m, rad, rad) of a sensor pose relative to a limb.

    `T_world_sensor` (4, 4) is the sensor frame in the world (origin at the centre of the
    electrode face, x along the 3-electrode axis, sensing face along -z); `capsules_world`
    (M, 7) is a chain of capsules ordered along the limb, consecutive ones sharing joint points
    (pass a sub-chain, e.g. `limb[:2]`, to leave out the hand or foot).

    Against one capsule, with axis line L (unit direction u) and radius r, the limb frame is:

    - X_l = +-u: `forward` * u when `forward` (+1 or -1) gives the direction of travel along the
      chain, else the sign making X_l . x_s >= 0 (the two agree while |theta_z| < 90 deg; past a
      sharp bend, such as a 90 deg elbow, only the travel direction says which way to turn);
    - Z_l = the sensor's z axis made perpendicular to X_l (normalised): the frame in which the
      sensor has no roll, so the sensor's rotation in the limb frame is exactly
      Ry(theta_y) @ Rz(theta_z);
    - Y_l = Z_l x X_l;
    - p_y = (o - c) . Y_l and p_z = (o - c) . Z_l - r, where o is the sensor origin and c its
      closest point on L: the lateral offset from the axis and the height above the limb's
      surface line facing the sensor (along the sensor normal when theta_y = 0);
    - theta_y = asin(a_z) and theta_z = atan2(-a_y, a_x), where a = X_l in sensor coordinates:
      theta_y > 0 is the sensor pitched nose down (its +x tipped towards the limb) and
      theta_z > 0 is the sensor turned counter-clockwise, seen from +Z_l, from the limb axis.

    So a sensor straight above a horizontal limb, facing down with x along the limb, h above
    its surface, has y = (0, h, 0, 0) (the paper's y_0 with h the start height); position along
    the axis and roll about it, which a cylinder does not reveal, do not enter. Past the ends of
    the chain the end capsule's axis line is extended.

    Joints (elbow, knee, wrist, ankle): each joint k has the plane through it bisecting the two
    segment directions (normal n_k = u_{k-1} + u_k, normalised). Within `JOINT_BLEND` of that
    plane the label blends from the proximal capsule's to the distal capsule's with a C2 step
    of the signed distance (o - J_k) . n_k; outside, it is exactly one capsule's label. So the
    label is continuous everywhere: p_z ramps across a change of radius, and the axis direction
    (theta_y, theta_z) turns smoothly through the bend over 2 * JOINT_BLEND of travel.
    """
    T = _rigid_transform(T_world_sensor)
    capsules = _capsule_array(capsules_world)
    if forward not in (None, 1, -1):
        raise ValueError(f"forward must be None, 1 or -1, got {forward!r}")
    if capsules.ndim != 2 or len(capsules) == 0:
        raise ValueError(f"capsules must have shape (M, 7) with M >= 1, got {capsules.shape}")
    starts, ends, radii = capsules[:, :3], capsules[:, 3:6], capsules[:, 6]
    if radii.min() <= 0:
        raise ValueError("capsule radii must be positive")
    lengths = np.linalg.norm(ends - starts, axis=1)
    if lengths.min() < 1e-9:
        raise ValueError("capsules must have distinct endpoints")
    if len(capsules) > 1 and np.linalg.norm(ends[:-1] - starts[1:], axis=1).max() > 1e-6:
        raise ValueError("consecutive capsules must share their joint point (end of one = start of the next)")
    axes = (ends - starts) / lengths[:, None]
    origin, R = T[:3, 3], T[:3, :3]
    if len(capsules) == 1:  # no joint to blend across
        return np.zeros(4) + _capsule_label(origin, R, starts[0], axes[0], radii[0], forward)
    bisectors = axes[:-1] + axes[1:]
    bisector_norms = np.linalg.norm(bisectors, axis=1)
    if np.any(bisector_norms < 1e-9):
        raise ValueError("consecutive capsules fold back onto each other")
    past = _smootherstep(
        0.5 + 0.5 * np.einsum("ij,ij->i", origin - starts[1:], bisectors / bisector_norms[:, None]) / JOINT_BLEND
    )
    weights = np.cumprod(np.concatenate([[1.0], past])) * (1.0 - np.concatenate([past, [0.0]]))
    label = np.zeros(4)
    for i in np.flatnonzero(weights):
        label += weights[i] * _capsule_label(origin, R, starts[i], axes[i], radii[i], forward)
    return label
