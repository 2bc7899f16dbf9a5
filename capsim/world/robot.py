"""Facts of the robot: the PR2 right arm's joints, their velocity limits, its joint servos' gains,
its postures and the sites of the tool (assets/pr2_right_arm.xml, assets/sensor_tool.xml).

Facts only, and named accessors into a compiled model; no control and no IK here.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = [
    "ARM_GAINS", "ARM_JOINTS", "DEFAULT_GAINS", "FT_SITE", "IK_SEEDS", "JOINT_VELOCITY_LIMITS", "REST_POSTURE",
    "SENSOR_SITE", "TOOL_FRAME_SITE", "JointGains", "arm_qpos_index", "site_pose",
]

SENSOR_SITE = "sensor"
"""The sensor frame's site on the tool (`capsim.sensing.layout`'s frame)."""
TOOL_FRAME_SITE = "r_gripper_tool_frame"
"""The PR2's tool frame site on the gripper."""
FT_SITE = "ft_sensor"
"""The force/torque sensor's site on the tool."""

JOINT_VELOCITY_LIMITS = {
    "r_shoulder_pan_joint": 2.088,
    "r_shoulder_lift_joint": 2.082,
    "r_upper_arm_roll_joint": 3.27,
    "r_elbow_flex_joint": 3.3,
    "r_forearm_roll_joint": 3.6,
    "r_wrist_flex_joint": 3.078,
    "r_wrist_roll_joint": 3.6,
}
"""PR2 joint velocity limits (rad/s), shoulder to wrist; the controller enforces them."""


@dataclass(frozen=True)
class JointGains:
    """One gain set of the arm's joint PIDs, shoulder to wrist (JOINT_VELOCITY_LIMITS order), in the
    PR2 controllers' units: torque = p e + d de/dt + clamp(i integral(e dt), +-i_clamp) for a joint
    error e (rad); p in N m/rad, d in N m s/rad, i in N m/(rad s), i_clamp in N m (0: no integral)."""

    p: tuple[float, ...]
    d: tuple[float, ...]
    i: tuple[float, ...]
    i_clamp: tuple[float, ...]
    source: str

    def __post_init__(self) -> None:
        for name in ("p", "d", "i", "i_clamp"):
            values = getattr(self, name)
            if len(values) != len(JOINT_VELOCITY_LIMITS) or not all(np.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"{name} must be {len(JOINT_VELOCITY_LIMITS)} non-negative gains, got {values!r}")
        if min(self.p) <= 0:
            raise ValueError(f"every proportional gain must be positive, got {self.p!r}")


_PR2_D = (18.0, 10.0, 6.0, 4.0, 6.0, 4.0, 4.0)
_PR2_I = (800.0, 700.0, 600.0, 450.0, 300.0, 300.0, 300.0)
_PR2_I_CLAMP = (4.0, 4.0, 4.0, 4.0, 2.0, 2.0, 2.0)
ARM_GAINS = {
    "lab": JointGains(
        p=(600.0, 1200.0, 250.0, 175.0, 75.0, 75.0, 75.0), d=_PR2_D, i=_PR2_I, i_clamp=_PR2_I_CLAMP,
        source="the paper's lab's PR2 dressing gains: gt-ros-pkg/hrl-assistive, hrl_dressing/scripts/"
               "pr2_arm_controllers_grasp.yaml (its active set, loaded by change_gains_pr2.sh beside it): the PR2 "
               "defaults with p lowered 4x on all joints but the shoulder lift",
    ),
    "lab-low": JointGains(
        p=(90.0, 80.0, 20.0, 22.0, 12.0, 27.5, 20.0), d=(10.0, 10.0, 2.0, 1.0, 1.0, 2.0, 2.0),
        i=(0.0,) * 7, i_clamp=(0.0,) * 7,
        source="the lab's low set: active in hrl-assistive's hrl_manipulation_task/params/"
               "pr2_arm_controllers_grasp.yaml (right arm), commented out in the dressing file; its integral "
               "clamped to 0, so a PD",
    ),
    "pr2": JointGains(
        p=(2400.0, 1200.0, 1000.0, 700.0, 300.0, 300.0, 300.0), d=_PR2_D, i=_PR2_I, i_clamp=_PR2_I_CLAMP,
        source="the PR2's stock arm controller: PR2/pr2_robot, pr2_controller_configuration/pr2_arm_controllers.yaml",
    ),
    "soft-pd": JointGains(
        p=(150.0, 150.0, 150.0, 80.0, 80.0, 30.0, 30.0), d=(10.0, 10.0, 10.0, 5.0, 5.0, 1.5, 1.5),
        i=(0.0,) * 7, i_clamp=(0.0,) * 7,
        source="no source: the arm of assets/pr2_right_arm.xml and of every earlier capsim result (a PD)",
    ),
}
"""Gain sets of the arm's joint PIDs by name; `capsim.world.control.Controller` loads one into the model's
actuators. The paper drives the PR2 through "a low-gain joint PID" and gives no gains. Its lab's
files hold two low-gain sets: "lab", the active set of its PR2 dressing package (about 530 N/m
along the sensor normal at the tool in the trials' start poses, with integral terms), and
"lab-low", a PD (its integral clamped to 0) that is active in the lab's manipulation package and
left commented out in the dressing one (120-150 N/m). Which one the paper ran is not known.
DEFAULT_GAINS is "soft-pd" (190-210 N/m, no integral): its numbers have no source, but its
stiffness lies between the two lab sets, it has the PD form of "lab-low", and every shipped model
and table was made with it; experiments/sweeps/*_arm_gains.toml run the trials under each set."""
DEFAULT_GAINS = "soft-pd"
"""The gain set of assets/pr2_right_arm.xml and of every trial unless a `World` names another."""


REST_POSTURE = np.array([-0.3, -0.4, -2.6, -1.6, -1.6, -1.9, -0.5])
"""Arm posture (JOINT_VELOCITY_LIMITS order) with the elbow raised above the tool: the first
guess of inverse kinematics, so that solutions keep the arm's links above the person's limb."""

IK_SEEDS = np.array(
    [
        [0.3, -0.3, -2.6, -1.6, -1.4, -2.0, -0.5],
        [-0.8, -0.2, -2.4, -1.2, -1.8, -1.8, -0.8],
        [-0.6, 0.3, -1.6, -1.6, 1.6, -0.8, 0.0],
        [-1.2, 0.2, -1.4, -1.2, 1.4, -1.0, 0.0],
    ]
)
"""Further arm postures from which `solve_ik` restarts when a try does not converge."""

ARM_JOINTS = tuple(JOINT_VELOCITY_LIMITS)
"""The arm's joint names, shoulder to wrist."""


def arm_qpos_index(model: mujoco.MjModel) -> np.ndarray:
    """qpos addresses of the arm's joints (ARM_JOINTS order) in a compiled model."""
    return np.array([model.joint(name).qposadr[0] for name in ARM_JOINTS])


def site_pose(data: mujoco.MjData, site: int) -> np.ndarray:
    """World pose (4, 4) of a site (by id) in the current state of `data`."""
    pose = np.eye(4)
    pose[:3, :3] = data.site_xmat[site].reshape(3, 3)
    pose[:3, 3] = data.site_xpos[site]
    return pose
