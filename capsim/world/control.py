"""Arm control: a 10 Hz Cartesian controller and a force monitor (inverse kinematics to
convergence is `capsim.world.ik`, the robot's facts `capsim.world.robot`).

Rates: the `Controller` solves one differential-IK step (mink, daqp) per control period
(default 0.1 s, 10 Hz) and ramps the compliant position actuators' targets to the result over
the period; the physics runs at the model's own step in between (2 ms, 500 Hz), and the
`ForceMonitor` reads the force/torque sensor after every physics step.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import mink
import mujoco
import numpy as np

from capsim.geometry import check_pose
from capsim.world.ik import SOLVER
from capsim.world.robot import (
    ARM_GAINS,
    ARM_JOINTS,
    DEFAULT_GAINS,
    FT_SITE,
    JOINT_VELOCITY_LIMITS,
    SENSOR_SITE,
    JointGains,
)

__all__ = ["COLLISION_GAIN", "RETREAT_FORCE", "RETREAT_SPEED", "YIELD_FORCE", "Controller", "ForceMonitor"]

logger = logging.getLogger(__name__)

COLLISION_GAIN = 0.85
"""Fraction of the gap to the collision margin that one control step may close."""
RETREAT_SPEED = 1.0
"""Speed (m/s) of the compliant retreat at the force threshold (`Controller`, retreat): faster
than a person's sudden limb motion (~0.5 m/s peak for 6 cm in 0.2 s), within the PR2's joint
velocity limits at the tool's reach (~1.5 rad/s at 0.7 m)."""
YIELD_FORCE = (0.4, 0.7)
"""Fractions of the threshold between which the yield's speed rises from 0 to RETREAT_SPEED
while the arm runs (below the first it does not yield): 4-7 N for dressing, whose forces stay
under 1 N, and 8-14 N for bathing, whose wiping force stays under 5 N."""
RETREAT_FORCE = (0.05, 0.25)
"""The same after a force stop: the tripped arm gets away at full speed from any force that
remains."""
RATE_WINDOW = 0.03
"""Seconds over which `ForceMonitor` measures the force's rate."""


class ForceMonitor:
    """Watches the force/torque sensor and trips once the force magnitude exceeds `threshold` (N).

    Rate-aware with `lookahead` (s) > 0: it also trips once the force predicted that far ahead
    from its rate, |F| + max(d|F|/dt, 0) * lookahead, exceeds the threshold, so a force rising
    fast (a limb pushed into the tool) stops the arm before it gets there. The rate is the change
    over the last RATE_WINDOW (30 ms) of readings, not over one physics step, whose contact chatter
    would trip it on nothing.

    Once tripped it stays tripped (until `reset`), keeps the force and time it tripped at and a
    `message`, and logs the message as a warning.
    """

    def __init__(self, threshold: float = 10.0, lookahead: float = 0.0):
        if not (np.isfinite(threshold) and threshold > 0.0):
            raise ValueError(f"force threshold must be a positive number of newtons, got {threshold}")
        if not (np.isfinite(lookahead) and lookahead >= 0.0):
            raise ValueError(f"force lookahead must be a non-negative number of seconds, got {lookahead}")
        self.threshold = float(threshold)
        self.lookahead = float(lookahead)
        self.reset()

    def check(self, force: np.ndarray, time: float) -> bool:
        """Take one force reading (3,) in N at `time` (s); returns whether the monitor has tripped."""
        array = isinstance(force, np.ndarray)
        if (force.shape if array else np.shape(force)) != (3,):
            raise ValueError(f"a force reading is 3 finite numbers in newtons, got {force!r}")
        fx, fy, fz = (float(f) for f in (force.tolist() if array else force))  # tolist: fewer numpy calls
        magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
        if not math.isfinite(magnitude):
            raise ValueError(f"a force reading is 3 finite numbers in newtons, got {force!r}")
        self.magnitude = magnitude
        self.peak = max(self.peak, magnitude)
        predicted = magnitude
        self._history.append((magnitude, float(time)))
        while len(self._history) > 1 and self._history[1][1] <= time - RATE_WINDOW + 1e-9:
            self._history.popleft()
        oldest = self._history[0]
        if self.lookahead > 0.0 and time > oldest[1]:
            rate = (magnitude - oldest[0]) / (time - oldest[1])
            predicted = magnitude + max(rate, 0.0) * self.lookahead
        if not self.tripped and predicted > self.threshold:
            self.tripped = True
            self.trip_force = magnitude
            self.trip_time = float(time)
            what = (f"force {magnitude:.2f} N exceeded" if magnitude > self.threshold else
                    f"force {magnitude:.2f} N, rising to {predicted:.2f} N in {1000 * self.lookahead:.0f} ms, would exceed")
            self.message = f"{what} the {self.threshold:g} N threshold at t = {time:.3f} s; motion halted"
            logger.warning(self.message)
        return self.tripped

    def reset(self) -> None:
        """Re-arm the monitor."""
        self.tripped = False
        self.trip_force: float | None = None
        self.trip_time: float | None = None
        self.message: str | None = None
        self._history: deque[tuple[float, float]] = deque()
        self.magnitude = 0.0
        """The last force magnitude (N) read."""
        self.peak = 0.0
        """Largest force magnitude (N) read since the last reset (every physics step)."""


class Controller:
    """Drives the sensor frame of a `Scene` towards a Cartesian target.

    Each control period it moves an intermediate goal from the commanded sensor pose towards the
    target by at most `max_speed` (m/s) and `max_angular_speed` (rad/s), takes one mink
    differential-IK step towards it from the commanded configuration (FrameTask on the sensor
    site, PostureTask towards the starting posture, configuration and joint-velocity limits, and
    collision avoidance between the robot's rigid geoms and the limb), and ramps the compliant
    position actuators' targets linearly to the result over the period. The commanded
    configuration runs ahead of the compliant arm, as on a position-controlled robot. When the
    `monitor` trips, the targets freeze at the configuration the arm is in and stay there.

    The joint servos are PIDs with `gains` (`capsim.world.robot.ARM_GAINS`, default DEFAULT_GAINS),
    loaded into the scene's model as a PR2 controller manager loads a gain set: p and d are the
    position actuators' kp and kv (MuJoCo integrates them implicitly; the d acts on the joint's
    velocity, not on the error's), and the integral of each joint's error, i integral(e dt)
    clamped to +-i_clamp as the PR2's PIDs clamp it, is added to the actuator's target as the
    offset integral / p. A steady load within the clamps (the cloth pressed on a limb, a sleeve's
    drag) then no longer deflects the arm once the integral has taken it up. A force stop
    empties the integral and keeps it empty, so the stopped arm presses on nothing.

    With `retreat` (the follower's choice; data collection keeps the plain freeze), the arm yields
    to a contact force, as a force-limited admittance mode on a real arm: every physics step the
    actuators' targets (and the configuration the IK goes on from) move along J^+ v (damped
    least squares on the sensor site's position Jacobian), v along the sensor's normal away from
    the limb whenever the force the environment exerts on the tool has a component that way
    (along the force itself otherwise: following a sideways force dragged the tool along the limb
    into harder contacts in the jerk tests), at a speed rising from 0 to RETREAT_SPEED between
    the fractions YIELD_FORCE of the threshold (RETREAT_FORCE once tripped); feeding the joint
    damping's lag forward raised the peak forces of the jerk tests, so the targets lead by nothing.
    A tripped arm is frozen at the configuration it is in plus the joint offsets that hold it against gravity (so
    the actuators press on nothing) and goes on yielding from there. The tool gets out of the way
    of a limb that pushes into it, and stays where it is once the limb stops pushing.
    """

    def __init__(
        self,
        scene: "capsim.world.scene.Scene",
        *,
        monitor: ForceMonitor | None = None,
        control_period: float = 0.1,
        avoid_collisions: bool = True,
        collision_margin: float = 0.005,
        posture_cost: float = 1e-2,
        max_speed: float = 0.15,
        max_angular_speed: float = 0.6,
        retreat: bool = False,
        gains: JointGains | None = None,
    ):
        model = scene.model
        if not all(np.isfinite(v) and v > 0.0 for v in (max_speed, max_angular_speed)):
            raise ValueError(f"speed limits must be positive, got {max_speed} m/s and {max_angular_speed} rad/s")
        substeps = control_period / model.opt.timestep
        if not (np.isfinite(substeps) and substeps >= 1.0 and abs(substeps - round(substeps)) < 1e-6):
            raise ValueError(
                f"control_period must be a positive multiple of the physics step {model.opt.timestep} s, "
                f"got {control_period}"
            )
        self.scene = scene
        self.collision_margin = float(collision_margin)
        """How close (m) the IK lets the robot's rigid geoms come to the limb."""
        self.monitor = ForceMonitor() if monitor is None else monitor
        self.control_period = float(control_period)
        self.max_speed = float(max_speed)
        self.max_angular_speed = float(max_angular_speed)
        self._substeps = round(substeps)
        self._substep = self._substeps
        ik_model = scene.ik_model  # the arm's world without the washcloth's flex (its qpos comes first)
        self._nq = ik_model.nq
        self.configuration = mink.Configuration(ik_model)
        self._frame_task = mink.FrameTask(SENSOR_SITE, "site", position_cost=1.0, orientation_cost=0.5)
        self._posture_task = mink.PostureTask(ik_model, cost=posture_cost)
        self._limits: list[mink.Limit] = [
            mink.ConfigurationLimit(ik_model),
            mink.VelocityLimit(ik_model, JOINT_VELOCITY_LIMITS),
        ]
        if avoid_collisions:
            # mink 1.3 bounds the step's approach by gain * (distance - margin) / dt although its
            # QP variable is the step itself, so the gain is scaled by dt: each control step may
            # close 85 % of the gap to the margin.
            self._limits.append(
                mink.CollisionAvoidanceLimit(
                    ik_model,
                    [(list(scene.robot_geom_names), list(scene.limb_geom_names))],
                    gain=COLLISION_GAIN * min(self.control_period, 1.0),
                    minimum_distance_from_collisions=collision_margin,
                    collision_detection_distance=collision_margin + 0.05,
                )
            )
        self._actuated = model.jnt_qposadr[model.actuator_trnid[:, 0]]
        self._command = scene.data.qpos[:self._nq].copy()
        self._posture_task.set_target(self._command)
        self._ramp_from = self._command[self._actuated].copy()
        self._ramp_to = self._ramp_from.copy()
        self.target = scene.sensor_pose()
        self.retreat = bool(retreat)
        self._site = model.site(SENSOR_SITE).id
        self._ft_site = model.site(FT_SITE).id
        self._dofs = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        self.gains = ARM_GAINS[DEFAULT_GAINS] if gains is None else gains
        order = [ARM_JOINTS.index(model.joint(j).name) for j in model.actuator_trnid[:, 0]]
        self._kp = np.array(self.gains.p)[order]
        model.actuator_gainprm[:, 0] = self._kp
        model.actuator_biasprm[:, 1] = -self._kp
        model.actuator_biasprm[:, 2] = -np.array(self.gains.d)[order]
        self._ki = np.array(self.gains.i)[order]
        self._integral_clamp = np.array(self.gains.i_clamp)[order]
        self._integrates = bool(np.any(self._ki * self._integral_clamp > 0))
        self._integral = np.zeros(len(order))
        """Each joint's integral term (N m)."""

    @property
    def halted(self) -> bool:
        """Whether the force monitor has stopped the arm."""
        return self.monitor.tripped

    def set_target(self, pose: np.ndarray) -> None:
        """Set the world pose (4x4) the sensor frame should reach."""
        self.target = check_pose(pose).copy()

    def _intermediate_goal(self) -> mink.SE3:
        """The target, or the pose a control period's travel from the commanded one towards it."""
        current = self.configuration.get_transform_frame_to_world(SENSOR_SITE, "site")
        step = self.target[:3, 3] - current.translation()
        reach = self.max_speed * self.control_period
        if np.linalg.norm(step) > reach:
            step *= reach / np.linalg.norm(step)
        turn = (current.rotation().inverse() @ mink.SO3.from_matrix(self.target[:3, :3])).log()
        reach = self.max_angular_speed * self.control_period
        if np.linalg.norm(turn) > reach:
            turn *= reach / np.linalg.norm(turn)
        return mink.SE3.from_rotation_and_translation(
            current.rotation() @ mink.SO3.exp(turn), current.translation() + step
        )

    def step(self, duration: float | None = None) -> None:
        """Advance the simulation by `duration` seconds (default one control period)."""
        timestep = self.scene.model.opt.timestep
        steps = self._substeps if duration is None else duration / timestep
        if not (np.isfinite(steps) and steps >= 0.0 and abs(steps - round(steps)) < 1e-6):
            raise ValueError(f"duration must be a non-negative multiple of the physics step {timestep} s")
        scene, monitor, data = self.scene, self.monitor, self.scene.data
        ctrl = data.ctrl
        for _ in range(round(steps)):
            if self._substep == self._substeps:
                self._control_tick()
                self._substep = 0
            self._substep += 1
            alpha = self._substep / self._substeps
            servo_target = self._ramp_from + alpha * (self._ramp_to - self._ramp_from)
            ctrl[:] = servo_target + self._integral / self._kp if self._integrates else servo_target
            scene.step()
            if self._integrates and not monitor.tripped:
                error = servo_target - data.qpos[self._actuated]
                np.clip(self._integral + (timestep * self._ki) * error, -self._integral_clamp, self._integral_clamp,
                        out=self._integral)
            force = scene.ft_force()
            halted = monitor.tripped
            if monitor.check(force, data.time) and not halted:
                self._halt()
            if self.retreat and monitor.magnitude > self._yield_band()[0]:
                self._yield(force, monitor.magnitude, timestep)

    def _control_tick(self) -> None:
        if self.halted:
            return
        data = self.configuration.data
        data.mocap_pos[:] = self.scene.data.mocap_pos
        data.mocap_quat[:] = self.scene.data.mocap_quat
        self.configuration.update(self._command)
        self._frame_task.set_target(self._intermediate_goal())
        velocity = mink.solve_ik(
            self.configuration,
            [self._frame_task, self._posture_task],
            self.control_period,
            SOLVER,
            damping=1e-3,
            limits=self._limits,
        )
        self._command = self.configuration.integrate(velocity, self.control_period)
        self._ramp_from = self._ramp_to
        self._ramp_to = self._command[self._actuated].copy()

    def _halt(self) -> None:
        """Freeze the position targets at the arm's current configuration, the integral emptied."""
        self._integral[:] = 0.0
        self._command = self.scene.data.qpos[:self._nq].copy()
        self._ramp_from = self._command[self._actuated].copy()
        self._ramp_to = self._ramp_from.copy()
        if self.retreat:  # hold the arm against gravity, pressing on nothing
            self._ramp_to = self._ramp_to + self.scene.data.qfrc_bias[self._dofs] / self._kp
            self._ramp_from = self._ramp_to.copy()
        self.scene.data.ctrl[:] = self._ramp_to

    def _yield_band(self) -> tuple[float, float]:
        """The forces (N) between which the yield's speed rises from 0 to RETREAT_SPEED now
        (YIELD_FORCE, or RETREAT_FORCE once tripped); below the first the arm does not yield."""
        low, high = RETREAT_FORCE if self.monitor.tripped else YIELD_FORCE
        return low * self.monitor.threshold, high * self.monitor.threshold

    def _yield(self, force: np.ndarray, magnitude: float, timestep: float) -> None:
        """One physics step of the compliant yield and retreat (class docstring), for the force
        (3,, F/T axes) of magnitude `magnitude` (N), above `_yield_band`'s onset (below it the targets stay)."""
        low, high = self._yield_band()
        scene = self.scene
        rotation = scene.data.site_xmat[self._ft_site].reshape(3, 3)
        push = rotation @ force  # F/T axes -> world: what the environment exerts on the tool
        speed = RETREAT_SPEED * min((magnitude - low) / (high - low), 1.0)
        jacobian = np.zeros((3, scene.model.nv))
        mujoco.mj_jacSite(scene.model, scene.data, jacobian, None, self._site)
        j = jacobian[:, self._dofs]
        away = push / magnitude
        normal = scene.data.site_xmat[self._site].reshape(3, 3)[:, 2]  # away from the limb under the pad
        away = normal if away @ normal > 0 else away
        velocity = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), away * speed)
        step = velocity * timestep
        self._ramp_from = self._ramp_from + step
        self._ramp_to = self._ramp_to + step
        if not self.halted:  # the IK goes on from the yielded configuration
            self._command[self._actuated] += step
