"""Algorithm 2: capacitive contour following along a limb.

The `Follower` is the plant: the arm of a `Scene` under a `Controller`, the sensor read at
100 Hz (fast path, floating mode, then a seeded `Teensy`) into a window of the last 50
samples, and a 10 Hz end-effector target that each control period takes one action and
advances along the sensor's own x axis. `capsim.loop.policy.ContourPolicy` is the paper's
controller that chooses the actions.

What an action means. u = (u_y, u_z, u_theta_y, u_theta_z) is a discrete step of the
sensor's pose in the limb frame per control period: metres for the translation and radians for
the rotation, i.e. the change of the label it asks for. A label-space point y places the
sensor at L(y) = [Ry(theta_y) Rz(theta_z) | (0, p_y, p_z)] in the limb frame (as in
`capsim.world.human.sensor_label`), so the step in the end-effector (sensor) frame is
D = L(y_hat)^-1 L(y_hat + u). The new target is the old target times D, then moved
ADVANCE_SPEED * control period along its own x axis: T <- P D Trans(a, 0, 0). (With
y_hat = 0 the step is a plain translation (0, u_y, u_z) and rotation Ry(u_theta_y)
Rz(u_theta_z) of the sensor frame.)

What the loop adds to the paper's law (`capsim.loop.policy.LoopOptions`): here, the anti-windup band
(`anti_windup`). The target integrates the steps, but it is held within a band around the
sensor's *measured* pose (forward kinematics), so steps the compliant arm could not make (blocked
by the limb, or lagging a moving arm) are not added up: its offset from the measured pose, in the
measured sensor frame, within MAX_LEAD (1 cm, the advance over one estimate window: h / 100 Hz x
2 cm/s) along each axis, and its rotation within MAX_LEAD_ANGLE (0.1 rad: 1 cm over the 10 cm
span of the electrode grid). Inside the band it is the plain integration, so the arm's small
steady compliance error does not become an offset of the loop. Off: no band.
In a contact task (bathing, `press_limit` = inf) the band does not bound how far the target leads
the measured pose *into* the limb (-z of the sensor frame): there the lead is not windup but the
only way the paper's law can press the cloth through a compliant arm (its force is about the
arm's stiffness at the tool, 190-210 N/m with the default gains, times the lead), and a 1 cm
bound would cap the wiping force near 2 N whatever the law asks for. What bounds that lead is
the force: the arm's yield (8-14 N, `capsim.world.control.YIELD_FORCE`) and the 20 N stop.

Roll. The sensor cannot see its roll about the limb axis (a cylinder looks the same from every
side), and the four actions do not set it: yawing about the normal of a pitched sensor (up a
60 deg forearm, then round a 90 deg elbow) would turn the pitch into roll and leave the pad on
the side of the upper arm. So each new target is rolled about its own x axis until its y axis is
horizontal (`level`), as a Cartesian controller that holds the tool's roll in the robot's frame
does; on a limb lying on a support the pad then stays on the top of the limb.

Timing. `start` holds the arm still for one window (0.5 s) so that the first estimate has
50 samples. Then each control period: the policy maps the window to u, `act` applies it and
runs the physics for 0.1 s, sampling the sensor every 10 ms. A trial stops at the force
threshold (the `ForceMonitor`, rate-aware from the end of the first window: the arm, which
yields to large contact forces all along, then retreats compliantly from the contact, and the
trial goes on for HOLD_TICKS so that the force's aftermath is measured), after backing off from
a detected sensor fault ("fault", `Follower`), at the end of the limb (the sensor's
`traversal_progress` reaches the traversal's length), or at a time limit.

Readings near the limb: the fast path was fitted for plate-to-limb clearances from 4 mm
(`capsim.learning.collection.SENSOR_CLEARANCE`); a sample closer than that is read with the limb moved back
along the sensor normal to 4 mm, as data collection does (the reading saturates, as over soft
skin).
"""

from __future__ import annotations

import math
from typing import Protocol

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from capsim.constants import CONTROL_PERIOD, SAMPLE_RATE_HZ, WINDOW
from capsim.geometry import capsules_in_frame, label_pose, rigid_inverse
from capsim.learning.collection import clamped
from capsim.loop.faults import Fault, Jerk, SensorFaults
from capsim.loop.monitor import Detection, SensorMonitor
from capsim.loop.policy import LoopOptions
from capsim.sensing.readout import ReadoutConfig, Teensy
from capsim.world import scene as scenes
from capsim.world import traversal
from capsim.world.control import Controller, ForceMonitor
from capsim.world.robot import JointGains

__all__ = [
    "ADVANCE_SPEED",
    "MAX_LEAD",
    "MAX_LEAD_ANGLE",
    "Follower",
    "SensorModel",
    "level",
    "step_transform",
    "within_lead",
]

SAMPLES_PER_PERIOD = round(SAMPLE_RATE_HZ * CONTROL_PERIOD)
"""Samples per estimate and action (tau = 10)."""
ADVANCE_SPEED = 0.02
"""Speed (m/s) of the end effector along its own x axis."""
MAX_LEAD = ADVANCE_SPEED * WINDOW / SAMPLE_RATE_HZ
"""Largest offset (m) of the target from the measured pose along each axis (module docstring)."""
MAX_LEAD_ANGLE = MAX_LEAD / 0.1
"""Largest rotation (rad) of the target from the measured pose (module docstring)."""
RETREAT_SPEED = 0.05
"""Speed (m/s) of the back-off along the sensor normal after a detected sensor fault."""
RETREAT_TICKS = 5
"""Ticks (0.5 s) the follower holds at the end of the back-off before it stops ("fault")."""
FORCE_LOOKAHEAD = CONTROL_PERIOD
"""Seconds ahead the force stop predicts the force from its rate (`capsim.world.control.ForceMonitor`):
one control period, so a limb pushing into the tool trips it at 6-8 N rather than at 20."""
HOLD_TICKS = 10
"""Ticks (1 s) the follower keeps simulating after a force stop, the arm yielding to the contact,
before it reports the stop: the force's aftermath belongs to the trial."""


class SensorModel(Protocol):
    """What the follower needs of a sensor: `capsim.sensing.sensor.Sensor` or a stand-in."""

    def capacitance(self, capsules: np.ndarray) -> np.ndarray:
        """(..., 6) farads of capsules (..., M, 7) in the sensor frame."""
        ...


def within_lead(target: np.ndarray, measured: np.ndarray, press_limit: float = MAX_LEAD) -> np.ndarray:
    """`target` (4, 4) moved into the band around `measured` (4, 4): its offset in the measured
    frame clipped to MAX_LEAD per axis (to `press_limit` towards the limb, -z), its rotation from
    it to MAX_LEAD_ANGLE."""
    relative = np.eye(4)
    relative[:3, :3] = measured[:3, :3].T @ target[:3, :3]
    relative[:3, 3] = measured[:3, :3].T @ (target[:3, 3] - measured[:3, 3])
    angle = math.acos(min(max(0.5 * (np.trace(relative[:3, :3]) - 1.0), -1.0), 1.0))
    if angle > MAX_LEAD_ANGLE:
        rotation = Rotation.from_matrix(relative[:3, :3]).as_rotvec()
        relative[:3, :3] = Rotation.from_rotvec(rotation * (MAX_LEAD_ANGLE / angle)).as_matrix()
    relative[:3, 3] = np.clip(relative[:3, 3], [-MAX_LEAD, -MAX_LEAD, -press_limit], MAX_LEAD)
    return measured @ relative


def level(pose: np.ndarray) -> np.ndarray:
    """`pose` (4, 4) rolled about its own x axis until its y axis is horizontal (z axis up)."""
    x = pose[:3, 0]
    y = np.cross([0.0, 0.0, 1.0], x)
    norm = np.linalg.norm(y)
    if norm < 1e-6:
        raise ValueError("the sensor's x axis is vertical; its roll is undefined")
    out = pose.copy()
    out[:3, 1] = y / norm
    out[:3, 2] = np.cross(x, out[:3, 1])
    return out


def step_transform(estimate: np.ndarray, action: np.ndarray) -> np.ndarray:
    """D = L(y_hat)^-1 L(y_hat + u) (4, 4): the action as a motion of the sensor frame."""
    estimate, action = np.asarray(estimate, dtype=float), np.asarray(action, dtype=float)
    return rigid_inverse(label_pose(estimate)) @ label_pose(estimate + action)


class Follower:
    """The arm, the sensor and the 10 Hz target of Algorithm 2 over one limb (module docstring).

    Arguments: the built `scene`; `sensor` (capacitance of capsules in the sensor frame, farads);
    `readout` and `seed` of the Teensy; `force_threshold` (N) of the force stop; `time_limit`
    (s) of the traverse after the first window; `avoid_collisions` of the `Controller` (the
    rigid tool and arm keep 5 mm off the limb; the washcloth is meant to touch it); `press_limit`
    (m) of the anti-windup band towards the limb (module docstring; inf for a contact task);
    `gains` of the arm's joint PIDs (`capsim.world.robot.ARM_GAINS`; default `robot.DEFAULT_GAINS`).

    Faults (`capsim.loop.faults`): `faults` are injected, sensor faults into the counts as they are
    read (times after the start of the traverse), a jerk into the scene's limb. `monitor`
    (`capsim.loop.monitor.SensorMonitor`; default one calibrated on this sensor's free-space counts
    and the readout's noise, False for none) checks every frame and estimate; once it detects a
    fault (`detection`) the follower stops advancing and ignores the policy: it backs the sensor
    off along its own normal, away from the limb, by `retreat` metres at RETREAT_SPEED, holds
    there and then stops ("fault"). `events` lists (scene time, text) of injections, the
    detection and the response, in order.

    History, one row per 100 Hz sample from the start: `times` (s), `counts` (6), `forces`
    (F/T force, 3, N), `poses` (sensor, 4 x 4), `capsules` (limb, 3 x 7, world). One row per
    action: `tick_times` (when it was taken), `labels` (the true y then), `estimates` (y_hat)
    and `actions` (u).
    """

    def __init__(
        self,
        scene: scenes.Scene,
        sensor: SensorModel,
        *,
        force_threshold: float,
        seed: int,
        readout: ReadoutConfig | None = None,
        time_limit: float | None = None,
        avoid_collisions: bool = True,
        options: LoopOptions = LoopOptions(),
        faults: tuple[Fault, ...] = (),
        monitor: SensorMonitor | bool = True,
        retreat: float = 0.05,
        press_limit: float = MAX_LEAD,
        gains: JointGains | None = None,
    ):
        self.scene = scene
        self.sensor = sensor
        self.controller = Controller(
            scene,
            monitor=ForceMonitor(force_threshold),
            control_period=CONTROL_PERIOD,
            avoid_collisions=avoid_collisions,
            retreat=True,
            gains=gains,
        )
        self.teensy = Teensy(ReadoutConfig() if readout is None else readout, seed)
        self.options = options
        self.length = traversal.traversal_length(scene.limb_capsules_world(), scene.limb)
        self.time_limit = 2.0 * self.length / ADVANCE_SPEED if time_limit is None else float(time_limit)
        self.target = scene.sensor_pose()
        self.times: list[float] = []
        self.counts: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.forces: list[np.ndarray] = []
        self.sensor_poses: list[np.ndarray] = []
        self.capsules: list[np.ndarray] = []
        self.tick_times: list[float] = []
        self.estimates: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self._started_at: float | None = None
        self.faults = tuple(faults)
        self.sensor_faults = SensorFaults(self.faults, seed)
        self.jerks = [Jerk(f) for f in self.faults if f.name == "jerk"]
        if self.jerks:
            scene.limb_offset = lambda t: sum((j.offset(t) for j in self.jerks), np.zeros(3))
        if monitor is True:
            config = self.teensy.config
            free = np.asarray(sensor.capacitance(np.zeros((0, 7))), dtype=float) * config.counts_per_farad
            monitor = SensorMonitor(free, np.asarray(config.noise_std_counts))
        self.monitor = monitor or None
        self.retreat = float(retreat)
        self.press_limit = float(press_limit)
        self.events: list[tuple[float, str]] = []
        self._retreat_from: np.ndarray | None = None
        self._retreat_ticks = 0
        self._halted_ticks = 0
        self._label_time: float | None = None
        self._label = np.zeros(4)

    @property
    def detection(self) -> Detection | None:
        """The monitor's detection, if any."""
        return None if self.monitor is None else self.monitor.detection

    # State.
    @property
    def window(self) -> np.ndarray:
        """The last WINDOW samples of counts (50, 6), oldest first."""
        if len(self.counts) < WINDOW:
            raise RuntimeError("the first window is not full yet; call start()")
        return np.array(self.counts[-WINDOW:])

    def label(self) -> np.ndarray:
        """The true label of the sensor now (computed once per scene time)."""
        if self._label_time != self.scene.time:
            self._label, self._label_time = self.scene.label(), self.scene.time
        return self._label.copy()

    def progress(self) -> float:
        """Distance (m) of the sensor along the limb's traversal."""
        scene = self.scene
        return traversal.traversal_progress(scene.limb_capsules_world(), scene.limb, scene.sensor_pose()[:3, 3])

    def clearance(self, reach: float = 0.05) -> float:
        """The least distance (m) between the robot's rigid geoms and the limb now (`reach` where none is nearer)."""
        scene = self.scene
        model, data = scene.model, scene.data
        robot = [model.geom(name).id for name in scene.robot_geom_names]
        limb = [model.geom(name).id for name in scene.limb_geom_names]
        return min(mujoco.mj_geomDistance(model, data, r, g, reach, None) for r in robot for g in limb)

    @property
    def stop_reason(self) -> str | None:
        """None while running, else "force" (force stop), "fault" (backed off from a detected sensor
        fault), "end" (end of the limb) or "time" (time limit)."""
        if self.controller.halted and self._halted_ticks >= HOLD_TICKS:
            return "force"
        if self._retreat_ticks >= RETREAT_TICKS + round(self.retreat / (RETREAT_SPEED * CONTROL_PERIOD)):
            return "fault"
        if self.progress() >= self.length - 1e-3:
            return "end"
        if self._started_at is not None and self.scene.time - self._started_at >= self.time_limit - 1e-9:
            return "time"
        return None

    # Running.
    def start(self) -> None:
        """Hold the start pose for one window (0.5 s), filling the first window of readings."""
        self.controller.set_target(self.target)
        for _ in range(WINDOW // SAMPLES_PER_PERIOD):
            self._run_period()
        self._started_at = self.scene.time
        # The rate-aware stop from the traverse on: the first window holds the start while the
        # simulation settles (the washcloth drapes onto the skin).
        self.controller.monitor.lookahead = FORCE_LOOKAHEAD if self.options.rate_aware_stop else 0.0
        self.controller.monitor.peak = 0.0
        for jerk in self.jerks:
            jerk.onset = self._started_at + jerk.fault.at

    def act(self, action: np.ndarray, estimate: np.ndarray | None = None) -> None:
        """Apply one action u (4,) (module docstring), with the estimate y_hat (4,) it was computed
        at (default 0), then run one control period (0.1 s, 10 samples)."""
        if self._started_at is None:
            raise RuntimeError("call start() before act()")
        action = np.asarray(action, dtype=float)
        estimate = np.zeros(4) if estimate is None else np.asarray(estimate, dtype=float)
        if action.shape != (4,) or not np.all(np.isfinite(action)):
            raise ValueError(f"an action is 4 finite numbers, got {action!r}")
        self.tick_times.append(self.scene.time)
        self.labels.append(self.label())
        self.estimates.append(estimate.copy())
        self.actions.append(action.copy())
        if self.controller.halted:  # force stop: the arm yields (`Controller` retreat); watch the force
            self._halted_ticks += 1
            self._run_period()
            return
        if self.monitor is not None and self._retreat_from is None:
            self.monitor.estimate(self.scene.time, estimate)
        if self.detection is not None:
            self._back_off()
            return
        advance = np.eye(4)
        advance[0, 3] = ADVANCE_SPEED * CONTROL_PERIOD
        target = self.target @ step_transform(estimate, action) @ advance
        if self.options.anti_windup:
            target = within_lead(target, self.scene.sensor_pose(), self.press_limit)
        self.target = level(target)
        self.controller.set_target(self.target)
        self._run_period()

    def _back_off(self) -> None:
        """One tick of the response to a detected fault: no advance, the sensor backed off along
        its normal (+z, away from the limb) from where it was at the detection, then held."""
        if self._retreat_from is None:
            self._retreat_from = self.scene.sensor_pose()
            d = self.detection
            self.events.append((self.scene.time, f"fault detected at t = {d.time - self._started_at:.2f} s ({d.check}): {d.message}; "
                                                 f"stop advancing, back off {100 * self.retreat:.0f} cm and hold"))
        self._retreat_ticks += 1
        lift = np.eye(4)
        lift[2, 3] = min(self.retreat, RETREAT_SPEED * CONTROL_PERIOD * self._retreat_ticks)
        self.target = self._retreat_from @ lift
        self.controller.set_target(self.target)
        self._run_period()

    def _run_period(self) -> None:
        local = []
        for _ in range(SAMPLES_PER_PERIOD):
            self._aim_jerks()
            self.controller.step(1.0 / SAMPLE_RATE_HZ)
            scene = self.scene
            pose, capsules = scene.sensor_pose(), scene.limb_capsules_world()
            self.times.append(scene.time)
            self.forces.append(scene.ft_force())
            self.sensor_poses.append(pose)
            self.capsules.append(capsules)
            local.append(capsules_in_frame(capsules, pose))
        local = clamped(np.array(local))
        counts = self.teensy.read_batch(np.asarray(self.sensor.capacitance(local), dtype=float))
        times = np.array(self.times[-SAMPLES_PER_PERIOD:])
        if self._started_at is not None and self.sensor_faults.faults:
            before = set(self.sensor_faults.onsets)
            counts = self.sensor_faults.apply(times - self._started_at, counts)
            for i in sorted(set(self.sensor_faults.onsets) - before, key=self.sensor_faults.onsets.get):
                onset = self._started_at + self.sensor_faults.onsets[i]
                self.events.append((onset, f"fault injected: {self.sensor_faults.faults[i].describe()}"))
        if self.monitor is not None and self._started_at is not None:
            self.monitor.frames(times, counts)
        self.counts.extend(counts)

    def _aim_jerks(self) -> None:
        """Fix each jerk's direction at its onset (from the limb's nearest point to the sensor)."""
        scene = self.scene
        for jerk in self.jerks:
            if jerk.direction is None and scene.time + 1.0 / SAMPLE_RATE_HZ > jerk.onset:
                pose = scene.sensor_pose()
                jerk.aim(_nearest_on_limb(scene.limb_capsules_world(), pose[:3, 3]), pose)
                self.events.append((scene.time, f"fault injected: {jerk.fault.describe()}"))


def _nearest_on_limb(capsules: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The point (3,) of the limb's capsules' surfaces (M, 7) nearest to `point` (3,)."""
    start, axis = capsules[:, :3], capsules[:, 3:6] - capsules[:, :3]
    along = np.clip(np.sum((point - start) * axis, 1) / np.sum(axis * axis, 1), 0.0, 1.0)
    centres = start + along[:, None] * axis
    distance = np.linalg.norm(point - centres, axis=1) - capsules[:, 6]
    k = int(np.argmin(distance))
    direction = (point - centres[k]) / max(np.linalg.norm(point - centres[k]), 1e-12)
    return centres[k] + capsules[k, 6] * direction
