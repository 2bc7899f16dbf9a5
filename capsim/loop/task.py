"""The tasks (dressing, bathing) and one episode of a task in a world.

A `Task` is one object per task, in the shape of dm_control's (`initialize_episode`,
`after_step`, reward, termination): it holds no state of its own and says what its episodes are
made of, what they watch each control period and when they succeed. Both `capsim.loop.trial.run_trial`
and the gymnasium env (`capsim.loop.envs`) build their episodes with `Task.episode`.

================ ============================================ ============================================
                 `DRESSING`                                   `BATHING`
================ ============================================ ============================================
cover            gown                                         wet_cloth
y_desired        (0, 5 cm, 0, 0)                              (0, 1 cm, 0, 0)
force stop       10 N                                         20 N
retreat          5 cm (the sleeve 5 cm further from the arm)  2 cm (the cloth off the skin)
press limit      1 cm (`capsim.loop.follow.MAX_LEAD`)         none: the contact force is the lead through
                                                              the compliant arm (`capsim.loop.follow`)
start height     5 cm above the limb                          1 cm
setup            the `Sleeve` watch (`World.sleeve_radius_m`) the washcloth flex (`World.cloth_modulus_pa`,
                                                              `cloth_thickness_m`) on the soft limb
                                                              (`World.tissue_modulus_pa`), laid flat
                                                              under the plate and settled for the first
                                                              window; the `Powder`
                                                              (`World.wipe_pressure_pa`)
watch each tick  `Sleeve.update`; its failure (snag, slipped  `Powder.update`
                 off) stops the episode unless a force stop
                 came first
success          the end of the limb with the sleeve around   all visible powder wiped without a force
                 the upper arm, no force stop, no failure     stop
end              the end of the traversal                     the end, or a stall within half the
                                                              cloth of it (`Bathing.stalled`)
metrics          min_sleeve_slack_cm, snagged, slipped        powder_particles, powder_remaining,
                                                              powder_fraction_removed, powder_removed_at_pa
                                                              (and per band), powder_removed_by_arc_cm,
                                                              cloth_contact_fraction, stalled
comfortable      5 N                                          10 N
force (reward)
================ ============================================ ============================================

An `Episode` holds all of one run's state (the `capsim.loop.follow.Follower` with its scene, and
the task's watch), so any number of episodes can be stepped side by side in one process:
`start()` once (the first window), then per control period `step(action, estimate)`: the
action in, one control period (0.1 s) of physics and sensing, the task's watch; no loop inside.
`stop` is None while it runs, then "end", "time", "force", "fault" or the task's failure.

Adding a task: subclass `Task`, set its attributes and write `make_watch`, `after_step`,
`success` and `metrics` (and `prepare_scene`, `initialize_episode`, `failure`, `info` for the
env's info and `record_frame` for the recording where it needs them); then give it scenarios in
`capsim.loop.trial.SCENARIOS` and, for an env, an id in `capsim.ENVIRONMENTS`.

The world (`World`): the human motion's period and amplitude (`capsim.world.human.Motion`), the
Teensy readout (`capsim.sensing.readout.ReadoutConfig`: noise, per-pin and common drift), the gown
sleeve's opening, the washcloth's modulus and thickness (`capsim.world.washcloth`), the wipe
threshold (`capsim.world.powder`), the gain set of the arm's joint PIDs (`capsim.world.robot.ARM_GAINS`)
and what the loop adds to the paper's law (`capsim.loop.policy.LoopOptions`). Each default states
its source where it is defined; sweeps vary them.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capsim.loop.faults import Fault
from capsim.loop.follow import MAX_LEAD, SAMPLES_PER_PERIOD, Follower, SensorModel
from capsim.loop.monitor import SensorMonitor
from capsim.loop.policy import BATHING_TARGET, DRESSING_TARGET, LoopOptions
from capsim.loop.sleeve import Sleeve
from capsim.sensing.readout import ReadoutConfig
from capsim.world import human, robot, tissue, washcloth
from capsim.world import powder as powders
from capsim.world import scene as scenes
from capsim.world.powder import Powder

__all__ = ["BATHING", "DRESSING", "FORCE_STOP_PENALTY", "Bathing", "Dressing", "Episode", "Task", "World"]

FORCE_STOP_PENALTY = 10.0
"""What a force stop costs in the env's reward (`Task.reward`)."""


@dataclass(frozen=True)
class World:
    """The simulated world's parameters that are not the paper's method (module docstring)."""

    motion_period_s: float = human.MOTION_PERIOD
    """Period (s) of the scripted arm motion's main sinusoid (`capsim.world.human.MOTION_PERIOD`)."""
    motion_amplitude_m: float = human.MOTION_AMPLITUDE
    """Largest displacement (m) of the hand in the motion scenarios (the paper's 20 cm)."""
    readout: ReadoutConfig = field(default_factory=ReadoutConfig)
    """The Teensy model (noise, drifts, EMI)."""
    sleeve_radius_m: float = scenes.SLEEVE_RADIUS
    """Radius (m) of the gown sleeve's opening: its perimeter is the loop the limb must fit through."""
    loop: LoopOptions = field(default_factory=LoopOptions)
    """What the closed loop adds to the paper's PD law."""
    cloth_modulus_pa: float = washcloth.COMPRESSIVE_MODULUS
    """Compressive modulus (Pa) of the bathing washcloth (`capsim.world.washcloth`)."""
    cloth_thickness_m: float = washcloth.THICKNESS
    """Uncompressed thickness (m) of the bathing washcloth (`capsim.world.washcloth`)."""
    tissue_modulus_pa: float = tissue.MODULUS
    """Effective modulus (Pa) of the limbs' soft tissue under the washcloth (`capsim.world.tissue`)."""
    wipe_pressure_pa: float = powders.MIN_PRESSURE
    """Cloth contact pressure (Pa) that wipes powder off (`capsim.world.powder`)."""
    arm_gains: str = robot.DEFAULT_GAINS
    """Name of the arm's joint PID gain set (`capsim.world.robot.ARM_GAINS`)."""

    def __post_init__(self) -> None:
        if self.arm_gains not in robot.ARM_GAINS:
            raise ValueError(f"unknown arm_gains {self.arm_gains!r}; expected one of {', '.join(robot.ARM_GAINS)}")
        for name in ("motion_period_s", "sleeve_radius_m", "cloth_modulus_pa", "cloth_thickness_m", "tissue_modulus_pa"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.motion_amplitude_m) and self.motion_amplitude_m >= 0):
            raise ValueError(f"motion_amplitude_m must be a non-negative number, got {self.motion_amplitude_m!r}")
        if not (math.isfinite(self.wipe_pressure_pa) and self.wipe_pressure_pa >= 0):
            raise ValueError(f"wipe_pressure_pa must be a non-negative number, got {self.wipe_pressure_pa!r}")
        if self.cloth_thickness_m > washcloth.MAX_THICKNESS:
            raise ValueError(f"cloth_thickness_m must be at most {washcloth.MAX_THICKNESS} m, got {self.cloth_thickness_m!r}")


class Task(ABC):
    """What one task is (module docstring); stateless, its episodes hold the state."""

    name: str
    """dressing or bathing."""
    cover: str
    """Sensor cover (`capsim.sensing.sensor.Sensor`)."""
    desired: np.ndarray
    """y_desired (m, m, rad, rad)."""
    force_threshold: float
    """Force stop (N)."""
    retreat: float
    """How far (m) the sensor backs off along its normal on a detected sensor fault."""
    press_limit: float
    """How far (m) the target may lead the measured pose into the limb (`capsim.loop.follow`)."""
    start_height: float
    """Sensor height (m) above the limb at the start."""
    comfortable_force: float
    """Force (N) above which the env's reward charges for it (`reward`)."""

    def episode(self, person: str, posture: str, motion: str, *, sensor: SensorModel, seed: int, world: World | None = None,
                faults: tuple[Fault, ...] = (), training: tuple[np.ndarray, np.ndarray] | None = None,
                time_limit: float | None = None) -> Episode:
        """A new episode of this task for `person` in limb `posture` (`capsim.world.human.POSTURES`) with the
        scripted `motion` kind ("static" or one of `capsim.world.human.MOTION_KINDS`), seeded by `seed`
        (motion and readout noise), in `world` (default `World()`), with `faults` injected (`capsim.loop.faults`).

        The sensor-fault monitor is calibrated on the sensor's free-space counts, the readout's
        noise and `training` (the estimator's training mean and std of the counts, or None).
        `time_limit` (s) of the traverse defaults to the follower's (twice the nominal traverse)."""
        world = World() if world is None else world
        kind = None if motion == "static" else human.Motion(
            motion, amplitude=world.motion_amplitude_m, period=world.motion_period_s, seed=seed)
        scene = scenes.build_scene(person, posture, motion=kind, start_height=self.start_height)
        self.prepare_scene(scene, world)
        free_space = np.asarray(sensor.capacitance(np.zeros((0, 7))), dtype=float) * world.readout.counts_per_farad
        monitor = SensorMonitor(free_space, np.asarray(world.readout.noise_std_counts), training)
        follower = Follower(scene, sensor, force_threshold=self.force_threshold, seed=seed, readout=world.readout,
                            time_limit=time_limit, options=world.loop, faults=faults, monitor=monitor,
                            retreat=self.retreat, press_limit=self.press_limit, gains=robot.ARM_GAINS[world.arm_gains])
        return Episode(self, follower, self.make_watch(scene, world))

    def prepare_scene(self, scene: scenes.Scene, world: World) -> None:
        """Set the freshly built scene up for this task, before the follower (the arm's controller) is made."""

    @abstractmethod
    def make_watch(self, scene: scenes.Scene, world: World) -> Any:
        """The object that watches one episode (its per-task state)."""

    def initialize_episode(self, episode: Episode) -> None:
        """After the start hold (the first window), before the first action."""

    @abstractmethod
    def after_step(self, episode: Episode) -> None:
        """Watch the episode after each control period."""

    def failure(self, episode: Episode) -> str | None:
        """The task's own failure so far that stops the episode (None: none)."""
        return None

    def stalled(self, episode: Episode) -> bool:
        """Whether the traverse has gone as far as it can before the end of the limb (its stop is then "end")."""
        return False

    @abstractmethod
    def success(self, episode: Episode) -> bool:
        """Whether the ended episode succeeded."""

    @abstractmethod
    def metrics(self, episode: Episode) -> dict:
        """The task's own metrics of the ended episode."""

    def record_frame(self, episode: Episode) -> dict:
        """Extra keyword arguments of `capsim.loop.record.Recorder.log` for one frame ("scalars" is merged)."""
        return {}

    def info(self, episode: Episode) -> dict:
        """What the env adds to its `info` for this task."""
        return {}

    def reward(self, episode: Episode, advance: float) -> float:
        """The env's reward for the control period just run, in which the sensor advanced `advance`
        (m) along the traversal: 10 x `advance`, less the tracking error of the true label at the
        action (|p_y - y_desired_y| + |p_z - y_desired_z| in m, + 0.1 (|theta_y| + |theta_z|) in rad),
        less 0.01 per newton of the period's largest force above `comfortable_force`, less
        FORCE_STOP_PENALTY at a force stop."""
        follower = episode.follower
        label = follower.labels[-1]
        tracking = abs(label[0] - self.desired[0]) + abs(label[1] - self.desired[1]) + 0.1 * np.abs(label[2:]).sum()
        force = np.linalg.norm(np.array(follower.forces[-SAMPLES_PER_PERIOD:]), axis=1).max()
        reward = 10.0 * advance - tracking - 0.01 * max(force - self.comfortable_force, 0.0)
        return float(reward - FORCE_STOP_PENALTY if episode.stop == "force" else reward)


class Dressing(Task):
    """The gown sleeve pulled over the arm, hand -> shoulder (module docstring)."""

    name = "dressing"
    cover = "gown"
    desired = DRESSING_TARGET
    force_threshold = 10.0
    retreat = 0.05
    """Lifts the sleeve 5 cm further from the arm (doubling the clearance; the sleeve stays where
    it is on the arm)."""
    press_limit = MAX_LEAD
    """The anti-windup band's 1 cm."""
    start_height = 0.05
    comfortable_force = 5.0

    def make_watch(self, scene: scenes.Scene, world: World) -> Sleeve:
        return Sleeve(world.sleeve_radius_m)

    def after_step(self, episode: Episode) -> None:
        episode.watch.update(episode.scene)

    def failure(self, episode: Episode) -> str | None:
        return episode.watch.failure

    def success(self, episode: Episode) -> bool:
        """The end of the traversal with the sleeve around the upper arm (`Scene.sleeve_encircles(0)`),
        without a force stop and without the sleeve failing on the way."""
        return episode.stop == "end" and episode.scene.sleeve_encircles(0)

    def metrics(self, episode: Episode) -> dict:
        failure = episode.failure
        return {"min_sleeve_slack_cm": 100 * episode.watch.slack, "snagged": failure == "snag",
                "slipped": failure == "slipped off"}


class Bathing(Task):
    """The wet washcloth wiped along a limb, powder on it (module docstring)."""

    name = "bathing"
    cover = "wet_cloth"
    desired = BATHING_TARGET
    force_threshold = 20.0
    retreat = 0.02
    """Lifts the cloth 2 cm off the skin, releasing its pressure, and holds there."""
    press_limit = math.inf
    """Unbounded: the contact force is the lead through the compliant arm (bounded by the yield
    and the force stop)."""
    start_height = 0.01
    comfortable_force = 10.0

    stall_window = 10
    """Control periods (1 s) over which a traverse that advances less than `stall_progress` has stalled."""
    stall_progress = 0.001
    """Progress (m) under which the traverse has stalled."""
    stall_clearance = 0.001
    """How far (m) beyond the IK's collision margin the rigid tool may be from the limb for the margin
    to count as holding it."""

    def prepare_scene(self, scene: scenes.Scene, world: World) -> None:
        """Give the washcloth the world's cloth and the limb the world's tissue (`capsim.world.scene.dress_cloth`):
        the cloth is laid flat under the plate; it drapes and settles during the start hold."""
        scenes.dress_cloth(scene, cloth_modulus=world.cloth_modulus_pa, cloth_thickness=world.cloth_thickness_m,
                           tissue_modulus=world.tissue_modulus_pa)

    def stalled(self, episode: Episode) -> bool:
        """The stall rule: the sensor has advanced less than `stall_progress` in the last `stall_window`
        control periods, within half the folded cloth of the traversal's end, while the rigid tool is
        within `stall_clearance` of the IK's collision margin from the limb (the margin holds it
        there: the plate cannot be placed level at the end of a leg, whose foot rises beyond it)."""
        history, follower = episode.progress, episode.follower
        if len(history) <= self.stall_window or history[-1] < follower.length - 0.5 * washcloth.FOLDED_SIDE:
            return False
        if history[-1] - history[-1 - self.stall_window] >= self.stall_progress:
            return False
        return follower.clearance() <= follower.controller.collision_margin + self.stall_clearance

    def make_watch(self, scene: scenes.Scene, world: World) -> Powder:
        return Powder(scene, min_pressure=world.wipe_pressure_pa)

    def initialize_episode(self, episode: Episode) -> None:
        episode.watch.update(episode.scene)

    def after_step(self, episode: Episode) -> None:
        episode.watch.update(episode.scene)

    def success(self, episode: Episode) -> bool:
        """All visible powder wiped (`capsim.world.powder`, at `World.wipe_pressure_pa`) without a force stop."""
        return episode.stop != "force" and episode.watch.remaining == 0

    def metrics(self, episode: Episode) -> dict:
        """The powder's fractions, also at each of `capsim.world.powder.THRESHOLDS` and in each of its
        BANDS (by half-width in cm), the fraction wiped against the distance from the top line, how
        much of the time the cloth touched the skin, and whether the traverse ended in a stall."""
        powder = episode.watch
        return {
            "powder_particles": len(powder),
            "powder_remaining": powder.remaining,
            "powder_fraction_removed": powder.fraction_removed,
            "powder_removed_at_pa": {f"{p:g}": powder.fraction_removed_at(p) for p in powders.THRESHOLDS},
            "powder_removed_by_band_cm": {f"{100 * band:g}": {f"{p:g}": powder.fraction_removed_at(
                p, band_half_width=band) for p in powders.THRESHOLDS} for band in powders.BANDS},
            "powder_removed_by_arc_cm": powder.removed_by_arc(),
            "cloth_contact_fraction": powder.contact_fraction,
            "stalled": episode.follower.stop_reason is None and self.stalled(episode),
        }

    def info(self, episode: Episode) -> dict:
        return {"powder_remaining": episode.watch.remaining}

    def record_frame(self, episode: Episode) -> dict:
        powder, capsules = episode.watch, episode.scene.limb_capsules_world()
        return {"powder": (powder.positions(capsules), powder.wiped),
                "cloth": (episode.scene.cloth.positions(episode.scene.data), episode.scene.cloth.triangles),
                "scalars": {"powder_remaining": float(powder.remaining),
                            "powder_fraction_removed": float(powder.fraction_removed)}}


DRESSING = Dressing()
BATHING = Bathing()


class Episode:
    """One run of a task (`Task.episode`; module docstring): the `follower` (scene, arm, sensor,
    history) and the task's `watch`."""

    def __init__(self, task: Task, follower: Follower, watch: Any) -> None:
        self.task = task
        self.follower = follower
        self.watch = watch
        self.progress: list[float] = []
        """The sensor's progress (m) along the traversal after each control period."""

    @property
    def scene(self) -> scenes.Scene:
        """The episode's MuJoCo scene."""
        return self.follower.scene

    @property
    def observation(self) -> np.ndarray:
        """The last WINDOW samples of counts (50, 6), oldest first."""
        return self.follower.window

    def start(self) -> None:
        """Hold the start pose for one window (0.5 s), then let the task look (`Task.initialize_episode`)."""
        self.follower.start()
        self.task.initialize_episode(self)

    def step(self, action: np.ndarray, estimate: np.ndarray | None = None) -> None:
        """Apply one action u (4,) computed at the estimate y_hat (4,; default 0: a plain step of the
        sensor frame, `capsim.loop.follow`), run one control period, then the task's watch."""
        self.follower.act(action, estimate)
        self.progress.append(self.follower.progress())
        self.task.after_step(self)

    @property
    def halted(self) -> bool:
        """Whether the force stop has tripped."""
        return self.follower.controller.halted

    @property
    def failure(self) -> str | None:
        """The task's failure so far, unless a force stop came first (then None)."""
        return None if self.halted else self.task.failure(self)

    @property
    def stop(self) -> str | None:
        """None while the episode runs; else "force" once the force stop has tripped, or the task's
        failure, or the follower's stop ("end", "time", "fault"), or "end" where the task's traverse
        has stalled short of the end (`Task.stalled`)."""
        reason, failure = self.follower.stop_reason, self.failure
        if reason is None and failure is None:
            if self.halted or not self.task.stalled(self):
                return None
            reason = "end"
        return "force" if self.halted else failure or reason

    def success(self) -> bool:
        """Whether the ended episode succeeded (`Task.success`)."""
        return self.task.success(self)

    def metrics(self) -> dict:
        """The task's metrics of the ended episode (`Task.metrics`)."""
        return self.task.metrics(self)

