"""One trial of Algorithm 2 in one of the paper's scenarios, in a world whose parameters are explicit.

Scenarios (`SCENARIOS`):

================== ============ ========== ======================================================
dressing-static    dressing     static     arm horizontal, elbow 30 deg; start 5 cm above the hand
dressing-vertical  dressing     vertical   the arm tilts, the hand within +-20 cm up and down
dressing-lateral   dressing     lateral    the arm swings, the hand within +-20 cm sideways
bathing-leg        bathing_leg  static     thigh -> ankle, knee bent 30 deg; the cloth on the skin
bathing-arm        bathing_arm  static     hand -> shoulder, elbow 90 deg, forearm 60 deg down
================== ============ ========== ======================================================

Dressing: y_desired = (0, 5 cm, 0, 0), 10 N force stop, the paper's gains (the motion gains with
human motion); the gown sensor model. Bathing: y_desired = (0, 1 cm, 0, 0), 20 N, the static
gains; the wet-cloth sensor model; the trial starts with the sensor 1 cm above the skin and the
washcloth laid on it (`Washcloth.rest_on_limb`); the anti-windup band does not bound how far the
target presses into the limb (`Scenario.press_limit`, `capsim.loop.follow`).

The world (`World`): the human motion's period and amplitude (`capsim.world.human.Motion`), the
Teensy readout (`capsim.sensing.readout.ReadoutConfig`: noise, per-pin and common drift), the gown
sleeve's opening, the washcloth's modulus and thickness (`capsim.world.washcloth`), the wipe
threshold (`capsim.world.powder`), the gain set of the arm's joint PIDs (`capsim.world.robot.ARM_GAINS`)
and what the loop adds to the paper's law
(`capsim.loop.policy.LoopOptions`). Each default states its source where it is defined; sweeps vary
them.

Success, measured:
- Dressing: the sensor reaches the top of the shoulder (end of the traversal) with the sleeve
  around the upper arm (`Scene.sleeve_encircles(0)`), without a force stop and without the
  sleeve failing on the way (`Sleeve`).
- Bathing: all visible powder wiped (`capsim.world.powder`, at `World.wipe_pressure_pa`) without a
  force stop; every trial also reports the fraction each of `capsim.world.powder.THRESHOLDS` would have
  removed (`powder_removed_at_pa`), and the same for the particles within 1 cm of the top line
  (`powder_centre_removed_at_pa`, `capsim.world.powder.CENTRE_HALF_WIDTH`).

Metrics per trial, over the traverse (after the first window): the sensor origin's distance to
the limb surface measured as the paper did (to the segments wrist-elbow-shoulder or
hip-knee-ankle, minus their radius; 100 Hz); its true height p_z above the limb (10 Hz); mean
|p_y| of the estimate and of the truth; the F/T force magnitude (mean, max); the estimation
error (MAE per output, 10 Hz); force stops.
"""

from __future__ import annotations

import math
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from capsim.constants import WINDOW
from capsim.errors import ConfigurationError
from capsim.geometry import limb_distance
from capsim.loop.faults import Fault, parse_faults
from capsim.loop.follow import MAX_LEAD, Follower, SensorModel
from capsim.loop.monitor import SensorMonitor
from capsim.loop.policy import (
    BATHING_TARGET,
    DRESSING_TARGET,
    MOTION_GAINS,
    STATIC_GAINS,
    ContourPolicy,
    Gains,
    LoopOptions,
    PoseEstimator,
)
from capsim.sensing.readout import ReadoutConfig
from capsim.world import human, robot, traversal, washcloth
from capsim.world import powder as powders
from capsim.world import scene as scenes
from capsim.world.powder import Powder

__all__ = ["SCENARIOS", "TASKS", "Scenario", "Sleeve", "World", "check_sensor", "run_trial", "sleeve_slack", "surface_distance",
           "trial_seed"]


@dataclass(frozen=True)
class Scenario:
    """One of the paper's trial settings."""

    name: str
    """Scenario name (results.json key)."""
    pose: str
    """Limb pose (capsim.world.human.POSES)."""
    motion: str
    """Scripted motion kind (capsim.world.human.MOTION_KINDS)."""

    @property
    def task(self) -> str:
        """dressing or bathing."""
        return "dressing" if self.pose == "dressing" else "bathing"

    @property
    def cover(self) -> str:
        """Sensor cover: the gown for dressing, the wet cloth for bathing."""
        return "gown" if self.task == "dressing" else "wet_cloth"

    @property
    def desired(self) -> np.ndarray:
        """y_desired."""
        return DRESSING_TARGET if self.task == "dressing" else BATHING_TARGET

    @property
    def gains(self) -> Gains:
        """The paper's PD gains (the motion gains when the limb moves)."""
        return STATIC_GAINS if self.motion == "static" else MOTION_GAINS

    @property
    def force_threshold(self) -> float:
        """Force stop (N)."""
        return 10.0 if self.task == "dressing" else 20.0

    @property
    def retreat(self) -> float:
        """How far (m) the sensor backs off along its normal on a detected sensor fault: dressing
        lifts the sleeve 5 cm further from the arm (doubling the clearance; the sleeve stays
        where it is on the arm); bathing lifts the cloth 2 cm off the skin, releasing its
        pressure, and holds there."""
        return 0.05 if self.task == "dressing" else 0.02

    @property
    def press_limit(self) -> float:
        """How far (m) the target may lead the measured pose into the limb (`capsim.loop.follow`):
        the anti-windup band's 1 cm for dressing, unbounded for bathing, whose contact force is
        that lead through the compliant arm (bounded by the yield and the force stop)."""
        return MAX_LEAD if self.task == "dressing" else math.inf

    @property
    def start_height(self) -> float:
        """Sensor height (m) above the limb at the start."""
        return 0.05 if self.task == "dressing" else 0.01


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("dressing-static", "dressing", "static"),
        Scenario("dressing-vertical", "dressing", "vertical"),
        Scenario("dressing-lateral", "dressing", "lateral"),
        Scenario("bathing-leg", "bathing_leg", "static"),
        Scenario("bathing-arm", "bathing_arm", "static"),
    )
}
TASKS = {
    "dressing": ("dressing-static", "dressing-vertical", "dressing-lateral"),
    "bathing": ("bathing-leg", "bathing-arm"),
}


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
    wipe_pressure_pa: float = powders.MIN_PRESSURE
    """Mean cloth pressure (Pa) that wipes powder off (`capsim.world.powder`)."""
    arm_gains: str = robot.DEFAULT_GAINS
    """Name of the arm's joint PID gain set (`capsim.world.robot.ARM_GAINS`)."""

    def __post_init__(self) -> None:
        if self.arm_gains not in robot.ARM_GAINS:
            raise ValueError(f"unknown arm_gains {self.arm_gains!r}; expected one of {', '.join(robot.ARM_GAINS)}")
        for name in ("motion_period_s", "sleeve_radius_m", "cloth_modulus_pa", "cloth_thickness_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.motion_amplitude_m) and self.motion_amplitude_m >= 0):
            raise ValueError(f"motion_amplitude_m must be a non-negative number, got {self.motion_amplitude_m!r}")
        if not (math.isfinite(self.wipe_pressure_pa) and self.wipe_pressure_pa >= 0):
            raise ValueError(f"wipe_pressure_pa must be a non-negative number, got {self.wipe_pressure_pa!r}")
        if self.cloth_thickness_m > washcloth.MAX_THICKNESS:
            raise ValueError(f"cloth_thickness_m must be at most {washcloth.MAX_THICKNESS} m, got {self.cloth_thickness_m!r}")

    def configure_washcloth(self, scene: scenes.Scene) -> None:
        """Give a bathing scene's washcloth this world's modulus and thickness (the compiled model
        is left as built where they are the defaults) and lay it on the skin (`Washcloth.rest_on_limb`)."""
        cloth = washcloth.Washcloth(scene.model, scene.limb_geom_names)
        if (self.cloth_modulus_pa, self.cloth_thickness_m) != (washcloth.COMPRESSIVE_MODULUS, washcloth.THICKNESS):
            cloth.configure(modulus=self.cloth_modulus_pa, thickness=self.cloth_thickness_m)
        cloth.rest_on_limb(scene.data)


def trial_seed(seed: int, scenario: str, participant: str, trial: int) -> int:
    """The seed of one trial's motion and readout noise: a function of its coordinates only."""
    key = [seed, list(SCENARIOS).index(scenario), human.PERSON_NAMES.index(participant), trial]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def surface_distance(points: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """Distance (N,) from points (N, 3) to the surface of the first two capsules (N, >=2, 7):
    segments wrist-elbow-shoulder (arm) or hip-knee-ankle (leg), minus their radius."""
    return limb_distance(points[:, None], capsules[:, :2])[:, 0]


def sleeve_slack(scene: scenes.Scene, radius: float, samples: int = 48) -> float | None:
    """Perimeter (m) the sleeve's opening has to spare around the limb where it is now; None when
    no part of the limb crosses the opening's plane.

    The opening is fabric of fixed perimeter 2 pi `radius` (woven cloth barely stretches), held
    by the robot at its top (the point of the ring nearest the tool). It can take any shape, so
    it passes over the limb as long as a loop of that perimeter from the grip point can enclose
    the limb's cross-section in the opening's plane: the shortest such loop is the perimeter of
    the convex hull of the grip point and the cross-section. The cross-section of each capsule is
    the union of the discs its spheres cut from the plane, sampled along its axis.
    """
    opening = scene.site_pose(scenes.SLEEVE_SITE)
    centre, normal, axes = opening[:3, 3], opening[:3, 0], opening[:3, 1:3]
    grip = centre + radius * opening[:3, 2]
    t = np.linspace(0.0, 1.0, samples)[:, None]
    angles = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles)])
    points = [(grip - centre) @ axes]
    for capsule in scene.limb_capsules_world():
        spheres = capsule[:3] + t * (capsule[3:6] - capsule[:3])
        depth = (spheres - centre) @ normal
        cut = np.abs(depth) < capsule[6]
        if not cut.any():
            continue
        discs = np.sqrt(capsule[6] ** 2 - depth[cut] ** 2)
        middles = (spheres[cut] - centre) @ axes
        points.append((middles[:, None, :] + discs[:, None, None] * circle).reshape(-1, 2))
    if len(points) == 1:
        return None
    return 2.0 * math.pi * radius - float(ConvexHull(np.vstack(points)).area)


class Sleeve:
    """Watches the gown sleeve over a trial (`sleeve_slack`): it snags where the limb's
    cross-section no longer fits through its opening, and slips off where, once the limb has
    entered it, no part of the limb crosses the opening any more."""

    def __init__(self, radius: float = scenes.SLEEVE_RADIUS) -> None:
        self.radius = float(radius)
        self.slack = math.inf
        """Smallest spare perimeter so far (m)."""
        self.entered = False
        """Whether the limb has entered the opening."""
        self.failure: str | None = None
        """None, "snag" or "slipped off"."""

    def update(self, scene: scenes.Scene) -> str | None:
        """Check the sleeve where it is now; returns the failure, if any, so far."""
        slack = sleeve_slack(scene, self.radius)
        inside = slack is not None
        self.entered |= inside
        if inside:
            self.slack = min(self.slack, slack)
        if self.failure is None and inside and slack < 0.0:
            self.failure = "snag"
        elif self.failure is None and self.entered and not inside:
            self.failure = "slipped off"
        return self.failure


def check_sensor(sensor: SensorModel) -> None:
    """Evaluate the sensor once in free space; a missing or unreadable fitted fast path is a ConfigurationError."""
    try:
        sensor.capacitance(np.zeros((0, 7)))
    except FileNotFoundError as error:
        raise ConfigurationError(str(error).splitlines()[0]) from None
    except (KeyError, ValueError, OSError) as error:
        raise ConfigurationError(f"the sensor model cannot be evaluated: {str(error).splitlines()[0]}") from None


def run_trial(
    scenario: Scenario,
    participant: str,
    trial: int,
    estimator: PoseEstimator,
    *,
    sensor: SensorModel,
    seed: int = 0,
    record: Path | None = None,
    world: World | None = None,
    faults: tuple[Fault | str, ...] = (),
) -> dict:
    """Run one trial in `world` (default `World()`) with `faults` injected (`capsim.loop.faults`);
    returns its metrics (SI and the paper's cm) and its time series.

    The sensor-fault monitor (`capsim.loop.monitor`) always runs, calibrated on the sensor's free-space
    counts, the readout's noise and, for a trained estimator, its training normalisation. Fault
    metrics: `faults` (as parsed), `fault_at_s` (first injection, s after the start of the
    traverse), `fault_detected`, `detection_check`, `detection_latency_s` (detection minus the
    first injection; negative where the monitor tripped before it), `fault_action` (what the robot
    did: "stopped advancing, backed off N cm and held", "force stop, compliant retreat" or "none") and `events` (text log)."""
    world = World() if world is None else world
    faults = parse_faults(faults)
    rng_seed = trial_seed(seed, scenario.name, participant, trial)
    motion = None if scenario.motion == "static" else human.Motion(
        scenario.motion, amplitude=world.motion_amplitude_m, period=world.motion_period_s, seed=rng_seed)
    scene = scenes.build_scene(participant, scenario.pose, motion=motion, start_height=scenario.start_height)
    if scenario.task == "bathing":
        world.configure_washcloth(scene)
    normalisation = getattr(getattr(estimator, "estimator", None), "normalisation", None)
    free_space = np.asarray(sensor.capacitance(np.zeros((0, 7))), dtype=float) * world.readout.counts_per_farad
    monitor = SensorMonitor(free_space, np.asarray(world.readout.noise_std_counts),
                            None if normalisation is None else (normalisation.input_mean, normalisation.input_std))
    follower = Follower(scene, sensor, force_threshold=scenario.force_threshold, seed=rng_seed,
                        readout=world.readout, options=world.loop, faults=faults, monitor=monitor,
                        retreat=scenario.retreat, press_limit=scenario.press_limit,
                        gains=robot.ARM_GAINS[world.arm_gains])
    policy = ContourPolicy(estimator, scenario.gains, scenario.desired, options=world.loop)
    powder = Powder(scene, min_pressure=world.wipe_pressure_pa) if scenario.task == "bathing" else None
    sleeve = Sleeve(world.sleeve_radius_m) if scenario.task == "dressing" else None
    recording = nullcontext()
    if record is not None:
        from capsim.loop.record import Recorder  # rerun loads only when recording

        recording = Recorder(record, scene.model, sensor_site="sensor")
    started = time.perf_counter()
    with recording as recorder:
        follower.start()
        if powder is not None:
            powder.update(scene)
        logged = 0
        while follower.stop_reason is None:
            action, estimate = policy(follower.window, follower.label())
            follower.act(action, estimate)
            if recorder is not None:
                for _, text in follower.events[logged:]:
                    recorder.message(text, level="WARN")
                logged = len(follower.events)
            if powder is not None:
                powder.update(scene)
            else:
                sleeve.update(scene)
            if recorder is not None:
                _log(recorder, follower, powder)
            if sleeve is not None and sleeve.failure is not None and not follower.controller.halted:
                break
        failure = sleeve.failure if sleeve is not None and not follower.controller.halted else None
        stop = "force" if follower.controller.halted else failure or follower.stop_reason
        if recorder is not None:
            for _, text in follower.events[logged:]:
                recorder.message(text, level="WARN")
            detail = f" ({follower.controller.monitor.message})" if stop == "force" else ""
            recorder.message(f"stopped: {stop}{detail}")
    wall = time.perf_counter() - started

    begin = WINDOW
    times = np.array(follower.times)[begin:]
    poses = np.array(follower.poses)[begin:]
    capsules = np.array(follower.capsules)[begin:]
    forces = np.linalg.norm(np.array(follower.forces)[begin:], axis=1)
    distance = surface_distance(poses[:, :3, 3], capsules)
    labels, estimates = np.array(follower.labels).reshape(-1, 4), np.array(follower.estimates).reshape(-1, 4)
    ticks = np.array(follower.tick_times)
    every = slice(None, None, 10)  # progress at 10 Hz, interpolated to the samples
    progress = np.interp(times, times[every], [traversal.traversal_progress(c, scene.limb, p[:3, 3])
                                               for c, p in zip(capsules[every], poses[every])]) if len(times) else times
    if scenario.task == "dressing":
        success = stop == "end" and scene.sleeve_encircles(0)
    else:
        success = stop != "force" and powder.remaining == 0
    sensed = estimator.name != "open-loop" and len(labels) > 0
    error = np.abs(estimates - labels).mean(axis=0) if sensed else np.full(4, np.nan)
    metrics = {
        "scenario": scenario.name,
        "participant": participant,
        "trial": trial,
        "estimator": estimator.name,
        "seed": rng_seed,
        "success": bool(success),
        "stop": stop,
        "force_stop": stop == "force",
        "duration_s": float(times[-1] - times[0]) if len(times) else 0.0,
        "wall_s": wall,
        "progress_cm": 100 * float(follower.progress()),
        "length_cm": 100 * follower.length,
        "mean_distance_cm": 100 * float(distance.mean()) if len(times) else math.nan,
        "std_distance_cm": 100 * float(distance.std()) if len(times) else math.nan,
        "mean_height_cm": 100 * float(labels[:, 1].mean()) if len(labels) else math.nan,
        "mean_abs_py_cm": 100 * float(np.abs(estimates[:, 0]).mean()) if sensed else math.nan,
        "mean_abs_true_py_cm": 100 * float(np.abs(labels[:, 0]).mean()) if len(labels) else math.nan,
        "mean_force_n": float(forces.mean()) if len(times) else math.nan,
        "max_force_n": float(forces.max()) if len(times) else math.nan,
        "peak_force_n": follower.controller.monitor.peak,
        "mae_p_y_cm": 100 * float(error[0]),
        "mae_p_z_cm": 100 * float(error[1]),
        "mae_theta_y_deg": float(np.degrees(error[2])),
        "mae_theta_z_deg": float(np.degrees(error[3])),
        **_fault_metrics(follower, scenario, stop),
    }
    if powder is not None:
        metrics.update(powder_particles=len(powder), powder_remaining=powder.remaining,
                       powder_fraction_removed=powder.fraction_removed,
                       powder_removed_at_pa={f"{p:g}": powder.fraction_removed_at(p) for p in powders.THRESHOLDS},
                       powder_centre_removed_at_pa={f"{p:g}": powder.fraction_removed_at(
                           p, band_half_width=powders.CENTRE_HALF_WIDTH) for p in powders.THRESHOLDS})
    else:
        metrics.update(min_sleeve_slack_cm=100 * sleeve.slack, snagged=failure == "snag",
                       slipped=failure == "slipped off")
    series = {
        "time_s": (times - times[0]).tolist() if len(times) else [],
        "progress_m": progress.tolist(),
        "distance_m": distance.tolist(),
        "force_n": forces.tolist(),
        "tick_time_s": (ticks - ticks[0]).tolist() if len(ticks) else [],
        "truth": labels.tolist(),
        "estimate": estimates.tolist(),
        "tick_sensor_position_m": np.array(follower.poses)[np.searchsorted(follower.times, ticks), :3, 3].tolist(),
        "tick_sensor_y_axis": np.array(follower.poses)[np.searchsorted(follower.times, ticks), :3, 1].tolist(),
    }
    return {"metrics": metrics, "series": series}


def _fault_metrics(follower: Follower, scenario: Scenario, stop: str) -> dict:
    """The trial's faults, their detection and the robot's response (`run_trial`)."""
    started = follower.tick_times[0] if follower.tick_times else 0.0
    onsets = [follower.sensor_faults.onsets[i] for i in follower.sensor_faults.onsets]
    onsets += [j.onset - started for j in follower.jerks if j.direction is not None]
    first = min(onsets) if onsets else None
    detection = follower.detection
    if detection is not None and follower._retreat_from is not None:
        action = f"stopped advancing, backed off {100 * scenario.retreat:.0f} cm and held"
    elif stop == "force":
        action = "force stop, compliant retreat"
    else:
        action = "none"
    return {
        "faults": [f.describe() for f in follower.faults],
        "fault_at_s": first,
        "fault_detected": detection is not None,
        "detection_check": None if detection is None else detection.check,
        "detection_time_s": None if detection is None else detection.time - started,
        "detection_latency_s": None if detection is None or first is None else detection.time - started - first,
        "fault_action": action,
        "events": [f"t = {t - started:.2f} s: {text}" for t, text in follower.events],
    }


def _log(recorder, follower: Follower, powder: Powder | None) -> None:
    """One 10 Hz frame of the recording: scene, last reading, truth and estimate, errors, force, powder."""
    scene = follower.scene
    truth, estimate = follower.labels[-1], follower.estimates[-1]
    scalars = {f"error/{name}": float(e) for name, e in zip(("p_y", "p_z", "theta_y", "theta_z"), estimate - truth)}
    scalars["progress_m"] = follower.progress()
    if powder is not None:
        scalars["powder_remaining"] = float(powder.remaining)
        scalars["powder_fraction_removed"] = float(powder.fraction_removed)
    recorder.log(
        scene.time,
        scene.data,
        readings=follower.counts[-1],
        labels=truth,
        estimate=estimate,
        force=follower.forces[-1],
        capsules=scene.limb_capsules_world(),
        powder=None if powder is None else (powder.positions(scene.limb_capsules_world()), powder.wiped),
        scalars=scalars,
    )
