"""The MuJoCo world: a PR2-style right arm holding the capacitive sensing tool over a person's limb.

`build_scene` composes one model from `assets/pr2_right_arm.xml`, `assets/sensor_tool.xml` and a
person's limb in a posture (from `capsim.world.human`). The limb is three mocap capsules (proximal ->
distal) that follow the scripted motion exactly: the robot cannot push them, but they collide
with the tool, so the force/torque sensor feels them.

Where the person sits: each posture has a `Placement`, a heading and a centre in the robot's base
frame, and a torso lift. The limb root is turned about the vertical so that the traversal (hand
to shoulder for the arm, thigh to ankle for the leg) runs along the heading, then shifted so that
the centre of the traversal's bounding box (on the limb axis) lands on the placement's centre.
The rule depends only on the limb's own geometry, so it adapts to every person's size and to the
bend of the posture. The person is on the robot's right with the limb crossing in front of it
(heading -y, about 0.5 m ahead); a task traversal's centre lies some 0.35 m to the right of the
shoulder, because the wrist trails the sensor by 0.35 m. The numbers come from a search over
headings, centres and heights in which inverse kinematics reached every traversal point at 1,
5 and 10 cm for the smallest, the training and the largest person with the arm's links clear
of the limb; tests/test_scene.py checks this for all seven people at 1-5 cm. The bathing arm,
whose forearm hangs 60 degrees down, is turned by a further 0.37 rad so that the forearm hangs
towards the robot.

Sensor poses along a limb (`surface_pose`, ...) are `capsim.world.traversal`'s; the arm's facts are
`capsim.world.robot`'s and its inverse kinematics `capsim.world.ik`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from capsim import resources
from capsim.constants import COVERS, Cover
from capsim.geometry import capsules_to_parent
from capsim.world import human, tissue, washcloth
from capsim.world.ik import solve_ik
from capsim.world.robot import (
    ARM_JOINTS,
    FT_SITE,
    SENSOR_SITE,
    TOOL_FRAME_SITE,
    arm_qpos_index,
)
from capsim.world.traversal import (
    axis_points,
    start_pose,
    travel_direction,
)

ARM_XML = resources.asset("pr2_right_arm.xml")
TOOL_XML = resources.asset("sensor_tool.xml")

SHOULDER_PAN_HEIGHT = 0.790675
"""Height (m) of the shoulder-pan axis above the floor at zero torso lift."""
BASE_LINK_HEIGHT = 0.051
"""Height (m) of the PR2 base_link above the floor."""
TORSO_LIFT_RANGE = (0.0, 0.33)
"""PR2 torso lift travel (m)."""
TIMESTEP = 0.002
"""Physics step (s): 500 Hz."""

SLEEVE_SITE = "sleeve_opening"
SLEEVE_RADIUS = 0.11
"""Radius (m) of the gown sleeve opening (see assets/sensor_tool.xml)."""
ELECTRODE_GEOMS = tuple(f"electrode_{i}" for i in range(6))
TOOL_GEOMS = ("tool_handle", "ft_sensor", "tool_bracket", "tool_post", "sensor_plate") + ELECTRODE_GEOMS
"""Rigid tool geoms (the washcloth is a flex, not a geom: it is meant to touch the skin)."""
LIMB_GEOMS = ("limb_0", "limb_1", "limb_2")
"""Limb capsules, proximal -> distal (upper arm, forearm, hand or thigh, shin, foot)."""

DEFAULT_COVER: dict[str, Cover] = {
    "collection_arm": "none",
    "collection_leg": "none",
    "dressing": "gown",
    "bathing_arm": "wet_cloth",
    "bathing_leg": "wet_cloth",
}
"""The tool's cover in each posture (`capsim.constants.COVERS`)."""
_COVER_BODIES = {"gown": "sleeve", "wet_cloth": "washcloth"}
"""The body of assets/sensor_tool.xml that each cover attaches to the tool."""

@dataclass(frozen=True)
class Placement:
    """Where a posture's traversal sits relative to the robot.

    heading: world yaw (rad) of the traversal's overall horizontal direction.
    centre: world point (m) for the centre of the traversal's bounding box on the limb axis.
    torso_lift: PR2 torso lift (m) for this posture, in TORSO_LIFT_RANGE.
    """

    heading: float
    centre: tuple[float, float, float]
    torso_lift: float


PLACEMENTS: dict[str, Placement] = {
    "collection_arm": Placement(heading=-np.pi / 2, centre=(0.50, -0.50, 0.74), torso_lift=0.30),
    "collection_leg": Placement(heading=-np.pi / 2, centre=(0.50, -0.30, 0.44), torso_lift=0.0),
    "dressing": Placement(heading=-np.pi / 2, centre=(0.50, -0.55, 0.74), torso_lift=0.30),
    "bathing_arm": Placement(heading=-1.2, centre=(0.55, -0.75, 0.79), torso_lift=0.20),
    "bathing_leg": Placement(heading=-np.pi / 2, centre=(0.50, -0.65, 0.54), torso_lift=0.0),
}


def limb_root_transform(person: human.Person | str, posture: str) -> np.ndarray:
    """World <- limb-root transform (4x4) that places the person's limb for a posture (module doc)."""
    limb = human.posture_limb(posture)
    placement = PLACEMENTS[posture]
    points = axis_points(human.limb_capsules(person, posture), limb)
    travel = points[-1] - points[0]
    yaw = placement.heading - np.arctan2(travel[1], travel[0])
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotated = points @ rotation.T
    centre = 0.5 * (rotated.min(axis=0) + rotated.max(axis=0))
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = np.asarray(placement.centre) - centre
    return transform


class Scene:
    """A built world: the MuJoCo model and data plus named accessors (make one with `build_scene`).

    The limb follows `human.limb_capsules(person, posture, t, motion)` placed by `limb_root`;
    `set_time` and `step` keep the mocap capsules on the script.

    Attributes: model, data, person (`human.Person`), posture, limb ("arm" or "leg"), cover,
    motion, limb_root (world <- limb root, 4x4), arm_joint_names (ARM_JOINTS), arm_qpos_index
    (their qpos addresses), limb_geom_names (LIMB_GEOMS), robot_geom_names (the robot's geoms
    that collide with the limb), ik_model (the model without the washcloth's flex, for inverse
    kinematics: its qpos is the first ik_model.nq entries of the scene's, the flex's vertices
    come last) and cloth (the `capsim.world.washcloth.Washcloth`, or None without one).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        person: human.Person,
        posture: str,
        cover: Cover,
        motion: human.Motion | None,
        limb_root: np.ndarray,
        ik_model: mujoco.MjModel | None = None,
    ):
        self.model = model
        self.ik_model = model if ik_model is None else ik_model
        self.data = mujoco.MjData(model)
        self.person = person
        self.posture = posture
        self.limb = human.posture_limb(posture)
        self.cover = cover
        self.motion = motion
        self.limb_root = np.array(limb_root, dtype=float)
        self.arm_joint_names = ARM_JOINTS
        self.limb_geom_names = LIMB_GEOMS
        self.robot_geom_names = tuple(
            name
            for name in (model.geom(g).name for g in range(model.ngeom))
            if model.geom(name).contype[0] == 1
        )
        self.arm_qpos_index = arm_qpos_index(model)
        self.cloth = washcloth.Washcloth(model, LIMB_GEOMS) if cover == "wet_cloth" else None
        self._ft_site = model.site(FT_SITE).id
        self._tool_body = model.site(FT_SITE).bodyid[0]
        mocap = [int(model.body(name).mocapid[0]) for name in LIMB_GEOMS]
        consecutive = mocap == list(range(mocap[0], mocap[0] + len(mocap)))
        self._limb_mocap = slice(mocap[0], mocap[-1] + 1) if consecutive else np.array(mocap)  # a slice writes faster
        self._limb_lengths = 2.0 * model.geom_size[[model.geom(name).id for name in LIMB_GEOMS], 1]
        self._limb_quats = np.zeros((len(LIMB_GEOMS), 4))
        self._moving = motion is not None and motion.kind != "static"
        self.limb_offset = None
        """None, or a function of the scene time returning a world displacement (3,) of the whole
        limb added to the script (`capsim.loop.faults.Jerk.offset`: a sudden motion of the person)."""
        self._tool_weight = model.body_subtreemass[self._tool_body] * -model.opt.gravity
        force_address = model.sensor("ft_force").adr[0]
        # Views into `data` (its arrays never move), read every physics step by `ft_force`.
        self._ft_rotation = self.data.site_xmat[self._ft_site].reshape(3, 3)
        self._ft_force_reading = self.data.sensordata[force_address:force_address + 3]
        self._site_ids: dict[str, int] = {}
        # Validates limb_root once; the hot path below applies it directly.
        self._rest_capsules = human.transform_capsules(human.limb_capsules(person, posture), limb_root)
        self._scripted_at: float | None = None
        self._scripted = self._rest_capsules
        self.set_time(0.0)

    # Time and the scripted limb.
    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    def limb_capsules_world(self, t: float | None = None) -> np.ndarray:
        """The limb's capsules (3, 7) in the world frame at time t (default: now)."""
        t = self.time if t is None else t
        if not self._moving:
            capsules = self._rest_capsules.copy()
        else:
            if t != self._scripted_at:  # the script at the last time asked (placed every physics step, read after it)
                self._scripted = capsules_to_parent(human.limb_capsules(self.person, self.posture, t, self.motion),
                                                    self.limb_root)
                self._scripted_at = t
            capsules = self._scripted.copy()
        if self.limb_offset is not None:
            offset = self.limb_offset(t)
            capsules[:, :3] += offset
            capsules[:, 3:6] += offset
        return capsules

    def _place_limb(self, t: float) -> None:
        capsules = self.limb_capsules_world(t)
        axes = capsules[:, 3:6] - capsules[:, :3]
        # Checked in plain floats, which for three segments are faster than numpy's calls.
        lengths = [math.sqrt(x * x + y * y + z * z) for x, y, z in axes.tolist()]
        if max(abs(a - b) for a, b in zip(lengths, self._limb_lengths.tolist())) > 1e-6:
            raise ValueError(f"the limb's segment lengths changed at t = {t}: {np.array(lengths)}")
        quats = self._limb_quats
        for i, axis in enumerate(axes):
            mujoco.mju_quatZ2Vec(quats[i], axis)
        self.data.mocap_pos[self._limb_mocap] = 0.5 * (capsules[:, :3] + capsules[:, 3:6])
        self.data.mocap_quat[self._limb_mocap] = quats

    def set_time(self, t: float) -> None:
        """Jump to time t: place the limb on its script and recompute kinematics."""
        if not np.isfinite(t):
            raise ValueError(f"time must be finite, got {t}")
        self.data.time = t
        self._place_limb(t)
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int = 1) -> None:
        """Advance the physics by n steps, moving the limb along its script (a still limb: all n
        in one MuJoCo call)."""
        if not (self._moving or self.limb_offset is not None):
            if n > 0:
                mujoco.mj_step(self.model, self.data, nstep=n)
            return
        for _ in range(n):
            self._place_limb(self.data.time + self.model.opt.timestep)
            mujoco.mj_step(self.model, self.data)

    # The robot.
    def joint_positions(self) -> np.ndarray:
        """Arm joint angles (7,) in ARM_JOINTS order."""
        return self.data.qpos[self.arm_qpos_index].copy()

    def set_joint_positions(self, q: np.ndarray) -> None:
        """Teleport the arm to q (7,) at rest, with the position targets at q."""
        q = np.asarray(q, dtype=float)
        if q.shape != (len(ARM_JOINTS),) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint positions must be {len(ARM_JOINTS)} finite numbers, got {q!r}")
        self.data.qpos[self.arm_qpos_index] = q
        self.data.qvel[:] = 0.0
        self.data.ctrl[:] = q
        mujoco.mj_forward(self.model, self.data)

    def site_pose(self, name: str) -> np.ndarray:
        """World <- site transform (4x4) of a named site."""
        site = self._site_ids.get(name)
        if site is None:
            site = self._site_ids[name] = self.model.site(name).id
        pose = np.eye(4)
        pose[:3, :3] = self.data.site_xmat[site].reshape(3, 3)
        pose[:3, 3] = self.data.site_xpos[site]
        return pose

    def sensor_pose(self) -> np.ndarray:
        """World <- sensor transform (4x4) of the capacitive sensor frame."""
        return self.site_pose(SENSOR_SITE)

    def capsules_in_sensor_frame(self) -> np.ndarray:
        """The limb's capsules (3, 7) in the sensor frame, as the sensor model takes them."""
        return human.transform_capsules(self.limb_capsules_world(), np.linalg.inv(self.sensor_pose()))

    def label(self) -> np.ndarray:
        """Ground-truth label (p_y, p_z, theta_y, theta_z) of the sensor relative to the limb now, with
        the limb axis pointing the way of the traversal (`human.sensor_label`'s `forward`)."""
        return human.sensor_label(self.sensor_pose(), self.limb_capsules_world(), forward=int(travel_direction(self.limb)))

    def ft_force(self) -> np.ndarray:
        """Force (3,) in newtons that the environment exerts on the tool, in F/T axes.

        The F/T site's axes are parallel to the sensor frame. The tool's own weight is removed,
        as on a tared sensor with a known payload; a push up on the sensing face reads +z.
        """
        return self._ft_rotation.T @ self._tool_weight - self._ft_force_reading

    def ft_torque(self) -> np.ndarray:
        """Torque (3,) in N m that the environment exerts on the tool about the F/T site, F/T axes.

        The torque of the tool's own weight is removed, as in `ft_force`.
        """
        lever = self.data.subtree_com[self._tool_body] - self.data.site_xpos[self._ft_site]
        rotation = self.data.site_xmat[self._ft_site].reshape(3, 3)
        return rotation.T @ np.cross(lever, self._tool_weight) - self.data.sensor("ft_torque").data

    # The gown sleeve.
    def sleeve_encircles(self, capsule_index: int) -> bool:
        """Whether a limb capsule's axis passes through the gown sleeve's opening."""
        if self.cover != "gown":
            raise ValueError("the scene has no gown sleeve")
        if not 0 <= capsule_index < len(LIMB_GEOMS):
            raise ValueError(f"capsule_index must be in [0, {len(LIMB_GEOMS)}), got {capsule_index}")
        opening = self.site_pose(SLEEVE_SITE)
        centre, normal = opening[:3, 3], opening[:3, 0]
        capsule = self.limb_capsules_world()[capsule_index]
        d0, d1 = (capsule[:3] - centre) @ normal, (capsule[3:6] - centre) @ normal
        if d0 * d1 > 0.0 or d0 == d1:
            return False
        crossing = capsule[:3] + d0 / (d0 - d1) * (capsule[3:6] - capsule[:3])
        return bool(np.linalg.norm(crossing - centre) < SLEEVE_RADIUS)


def _robot_spec(cover: Cover, torso_lift: float) -> mujoco.MjSpec:
    """The arm with the tool in its gripper and the cover's attachment on it."""
    spec = mujoco.MjSpec.from_file(str(ARM_XML))
    tool = mujoco.MjSpec.from_file(str(TOOL_XML))
    spec.attach(tool, site=spec.site(TOOL_FRAME_SITE), prefix="tool:")
    # Attaching wants a prefix; the tool keeps its own names (electrode_0, sensor, ...).
    for elements in (spec.bodies, spec.geoms, spec.sites, spec.joints, spec.sensors):
        for element in elements:
            element.name = element.name.removeprefix("tool:")
    for sensor in spec.sensors:
        sensor.objname = sensor.objname.removeprefix("tool:")
    for name, body in _COVER_BODIES.items():
        if name != cover:
            spec.delete(spec.body(body))
    torso = spec.body("torso_lift_link")
    torso.pos = [torso.pos[0], torso.pos[1], SHOULDER_PAN_HEIGHT - BASE_LINK_HEIGHT + torso_lift]
    return spec


def _add_limb(spec: mujoco.MjSpec, capsules: np.ndarray) -> None:
    """Mocap capsules for the limb; they collide with the robot (contype 2, conaffinity 1)."""
    for name, capsule in zip(LIMB_GEOMS, capsules):
        body = spec.worldbody.add_body(name=name, mocap=True)
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[capsule[6], 0.5 * np.linalg.norm(capsule[3:6] - capsule[:3]), 0.0],
            contype=2,
            conaffinity=1,
            rgba=[0.9, 0.7, 0.6, 1.0],
        )


def _add_room(spec: mujoco.MjSpec) -> None:
    """A floor to look at (it collides with nothing) and a light."""
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.1],
        contype=0,
        conaffinity=0,
        rgba=[0.5, 0.5, 0.5, 1.0],
    )
    spec.worldbody.add_light(name="top", pos=[0.5, 0.0, 3.0], dir=[0.0, 0.0, -1.0])


def build_scene(
    person: str = "training",
    posture: str = "dressing",
    *,
    cover: Cover | Literal["auto"] = "auto",
    motion: human.Motion | None = None,
    limb_root: np.ndarray | None = None,
    torso_lift: float | None = None,
    start_height: float = 0.05,
) -> Scene:
    """Build the world for a person in a posture, with the arm holding the sensor at `start_pose`.

    cover: "none", "gown" (the sleeve), "wet_cloth" (the washcloth) or "auto" (DEFAULT_COVER of the posture).
    limb_root: world <- limb-root transform (4x4); default `limb_root_transform(person, posture)`.
    torso_lift: metres in TORSO_LIFT_RANGE; default the posture's Placement.
    start_height: sensor height (m) above the limb at `start_pose`, where inverse kinematics
    places the arm. A start the arm cannot reach raises ValueError.
    """
    subject = human.get_person(person)
    if posture not in human.POSTURES:
        raise ValueError(f"unknown posture {posture!r}; expected one of {human.POSTURES}")
    if cover == "auto":
        cover = DEFAULT_COVER[posture]
    if cover not in COVERS:
        raise ValueError(f"unknown cover {cover!r}; expected one of {COVERS} or 'auto'")
    lift = PLACEMENTS[posture].torso_lift if torso_lift is None else float(torso_lift)
    if not TORSO_LIFT_RANGE[0] <= lift <= TORSO_LIFT_RANGE[1]:
        raise ValueError(f"torso_lift must be in {TORSO_LIFT_RANGE} m, got {lift}")
    root = limb_root_transform(subject, posture) if limb_root is None else np.asarray(limb_root, dtype=float)
    if root.shape != (4, 4) or not np.all(np.isfinite(root)) or not np.allclose(root[3], [0, 0, 0, 1]):
        raise ValueError("limb_root must be a finite 4x4 homogeneous transform")

    spec = _robot_spec(cover, lift)
    spec.option.timestep = TIMESTEP
    _add_limb(spec, human.limb_capsules(subject, posture, 0.0, motion))
    _add_room(spec)
    ik_model = None
    if cover == "wet_cloth":
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE  # the flex's elasticity needs it
        ik_model = spec.compile()
        washcloth.attach(spec)
    scene = Scene(spec.compile(), subject, posture, cover, motion, root, ik_model)

    result = solve_ik(scene.ik_model, start_pose(scene.limb_capsules_world(0.0), posture, start_height))
    if not result.converged:
        raise ValueError(
            f"the arm cannot reach the start of the {posture} run for {person}: "
            f"{result.position_error * 1000:.1f} mm, {result.rotation_error:.3f} rad from the target"
        )
    scene.set_joint_positions(result.q[scene.arm_qpos_index])
    if scene.cloth is not None:
        dress_cloth(scene)
    return scene


def dress_cloth(scene: Scene, *, cloth_modulus: float = washcloth.COMPRESSIVE_MODULUS,
                cloth_thickness: float = washcloth.THICKNESS, tissue_modulus: float = tissue.MODULUS) -> None:
    """Give a washcloth scene its cloth (`capsim.world.washcloth`: modulus Pa, thickness m) and its soft
    limb (`capsim.world.tissue`: modulus Pa), and lay the cloth flat under the plate where it is now."""
    cloth = scene.cloth
    if cloth is None:
        raise ValueError("the scene has no washcloth")
    cloth.configure(modulus=cloth_modulus, thickness=cloth_thickness)
    tissue.soften(scene.model, cloth.limb_geoms, contact_mass=cloth.contact_mass, contact_area=washcloth.ELEMENT_AREA,
                  friction=washcloth.FRICTION, adhesion=washcloth.ADHESION, modulus=tissue_modulus)
    cloth.lay_on(scene.data)
