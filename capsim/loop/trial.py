"""One trial of Algorithm 2 in one of the paper's scenarios, in a world whose parameters are explicit.

Scenarios (`SCENARIOS`):

================== ============ ========== ======================================================
dressing-static    dressing     static     arm horizontal, elbow 30 deg; start 5 cm above the hand
dressing-vertical  dressing     vertical   the arm tilts, the hand within +-20 cm up and down
dressing-lateral   dressing     lateral    the arm swings, the hand within +-20 cm sideways
bathing-leg        bathing_leg  static     thigh -> ankle, knee bent 30 deg; the cloth on the skin
bathing-arm        bathing_arm  static     hand -> shoulder, elbow 90 deg, forearm 60 deg down
================== ============ ========== ======================================================

Each scenario names its task (`capsim.loop.task`: dressing or bathing), which sets the cover,
y_desired, the force stop, the retreat, the press limit, the start height, the per-episode setup,
the per-tick watch, the success rule and the task's own metrics; the scenario adds the limb posture,
the motion and the paper's gains (the motion gains with human motion). The world's parameters
are `capsim.loop.task.World`.

Metrics per trial, over the traverse (after the first window): the sensor origin's distance to
the limb surface measured as the paper did (to the segments wrist-elbow-shoulder or
hip-knee-ankle, minus their radius; 100 Hz); its true height p_z above the limb (10 Hz); mean
|p_y| of the estimate and of the truth; the F/T force magnitude (mean, max); the estimation
error (MAE per output, 10 Hz); force stops. And the task's metrics (`capsim.loop.task`).
"""

from __future__ import annotations

import math
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capsim.constants import WINDOW
from capsim.errors import ConfigurationError
from capsim.geometry import limb_distance
from capsim.learning.estimators import PoseEstimator
from capsim.loop.faults import Fault, parse_faults
from capsim.loop.follow import Follower, SensorModel
from capsim.loop.policy import MOTION_GAINS, STATIC_GAINS, ContourPolicy, Gains
from capsim.loop.task import BATHING, DRESSING, Episode, Task, World
from capsim.world import human, traversal

__all__ = ["SCENARIOS", "TASKS", "Scenario", "check_sensor", "run_trial", "surface_distance", "trial_seed"]


@dataclass(frozen=True)
class Scenario:
    """One of the paper's trial settings: a task in a limb posture with a scripted motion."""

    name: str
    """Scenario name (results.json key)."""
    task: Task
    """The task (`capsim.loop.task.DRESSING` or `BATHING`)."""
    posture: str
    """Limb posture (capsim.world.human.POSTURES)."""
    motion: str
    """Scripted motion kind (capsim.world.human.MOTION_KINDS)."""

    @property
    def gains(self) -> Gains:
        """The paper's PD gains (the motion gains when the limb moves)."""
        return STATIC_GAINS if self.motion == "static" else MOTION_GAINS


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("dressing-static", DRESSING, "dressing", "static"),
        Scenario("dressing-vertical", DRESSING, "dressing", "vertical"),
        Scenario("dressing-lateral", DRESSING, "dressing", "lateral"),
        Scenario("bathing-leg", BATHING, "bathing_leg", "static"),
        Scenario("bathing-arm", BATHING, "bathing_arm", "static"),
    )
}
TASKS: dict[str, tuple[str, ...]] = {
    task.name: tuple(name for name, s in SCENARIOS.items() if s.task is task) for task in (DRESSING, BATHING)
}
"""The scenario names of each task, by task name."""


def trial_seed(seed: int, scenario: str, participant: str, trial: int) -> int:
    """The seed of one trial's motion and readout noise: a function of its coordinates only."""
    key = [seed, list(SCENARIOS).index(scenario), human.PERSON_NAMES.index(participant), trial]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def surface_distance(points: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """Distance (N,) from points (N, 3) to the surface of the first two capsules (N, >=2, 7):
    segments wrist-elbow-shoulder (arm) or hip-knee-ankle (leg), minus their radius."""
    return limb_distance(points[:, None], capsules[:, :2])[:, 0]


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
    time_limit: float | None = None,
) -> dict:
    """Run one trial in `world` (default `World()`) with `faults` injected (`capsim.loop.faults`);
    returns its metrics (SI and the paper's cm) and its time series. The episode is the task's
    (`Task.episode`, seeded by `trial_seed`); `time_limit` (s) of the traverse defaults to the
    follower's (twice the nominal traverse).

    The sensor-fault monitor (`capsim.loop.monitor`) always runs, calibrated on the sensor's free-space
    counts, the readout's noise and, for a trained estimator, its training normalisation. Fault
    metrics: `faults` (as parsed), `fault_at_s` (first injection, s after the start of the
    traverse), `fault_detected`, `detection_check`, `detection_latency_s` (detection minus the
    first injection; negative where the monitor tripped before it), `fault_action` (what the robot
    did: "stopped advancing, backed off N cm and held", "force stop, compliant retreat" or "none") and `events` (text log)."""
    world = World() if world is None else world
    task = scenario.task
    rng_seed = trial_seed(seed, scenario.name, participant, trial)
    normalisation = estimator.normalisation
    episode = task.episode(participant, scenario.posture, scenario.motion, sensor=sensor, seed=rng_seed, world=world,
                           faults=parse_faults(faults), time_limit=time_limit,
                           training=None if normalisation is None else (normalisation.input_mean, normalisation.input_std))
    follower, scene = episode.follower, episode.scene
    policy = ContourPolicy(estimator, scenario.gains, task.desired, options=world.loop)
    recording = nullcontext()
    if record is not None:
        from capsim.loop.record import Recorder  # rerun loads only when recording

        recording = Recorder(record, scene.model, sensor_site="sensor")
    started = time.perf_counter()
    with recording as recorder:
        episode.start()
        logged = 0
        while episode.stop is None:
            action, estimate = policy(follower.window, follower.label())
            episode.step(action, estimate)
            if recorder is not None:
                for _, text in follower.events[logged:]:
                    recorder.message(text, level="WARN")
                logged = len(follower.events)
                _log(recorder, episode)
        stop = episode.stop
        if recorder is not None:
            for _, text in follower.events[logged:]:
                recorder.message(text, level="WARN")
            detail = f" ({follower.controller.monitor.message})" if stop == "force" else ""
            recorder.message(f"stopped: {stop}{detail}")
    wall = time.perf_counter() - started

    begin = WINDOW
    times = np.array(follower.times)[begin:]
    poses = np.array(follower.sensor_poses)[begin:]
    capsules = np.array(follower.capsules)[begin:]
    forces = np.linalg.norm(np.array(follower.forces)[begin:], axis=1)
    distance = surface_distance(poses[:, :3, 3], capsules)
    labels, estimates = np.array(follower.labels).reshape(-1, 4), np.array(follower.estimates).reshape(-1, 4)
    ticks = np.array(follower.tick_times)
    every = slice(None, None, 10)  # progress at 10 Hz, interpolated to the samples
    progress = np.interp(times, times[every], [traversal.traversal_progress(c, scene.limb, p[:3, 3])
                                               for c, p in zip(capsules[every], poses[every])]) if len(times) else times
    success = episode.success()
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
        **_fault_metrics(follower, task, stop),
        **episode.metrics(),
    }
    series = {
        "time_s": (times - times[0]).tolist() if len(times) else [],
        "progress_m": progress.tolist(),
        "distance_m": distance.tolist(),
        "force_n": forces.tolist(),
        "tick_time_s": (ticks - ticks[0]).tolist() if len(ticks) else [],
        "truth": labels.tolist(),
        "estimate": estimates.tolist(),
        "tick_sensor_position_m": np.array(follower.sensor_poses)[np.searchsorted(follower.times, ticks), :3, 3].tolist(),
        "tick_sensor_y_axis": np.array(follower.sensor_poses)[np.searchsorted(follower.times, ticks), :3, 1].tolist(),
    }
    return {"metrics": metrics, "series": series}


def _fault_metrics(follower: Follower, task: Task, stop: str) -> dict:
    """The trial's faults, their detection and the robot's response (`run_trial`)."""
    started = follower.tick_times[0] if follower.tick_times else 0.0
    onsets = [follower.sensor_faults.onsets[i] for i in follower.sensor_faults.onsets]
    onsets += [j.onset - started for j in follower.jerks if j.direction is not None]
    first = min(onsets) if onsets else None
    detection = follower.detection
    if detection is not None and follower._retreat_from is not None:
        action = f"stopped advancing, backed off {100 * task.retreat:.0f} cm and held"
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


def _log(recorder, episode: Episode) -> None:
    """One 10 Hz frame of the recording: scene, last reading, truth and estimate, errors, force, and
    what the task adds (`Task.record_frame`: the powder)."""
    follower, scene = episode.follower, episode.scene
    truth, estimate = follower.labels[-1], follower.estimates[-1]
    scalars = {f"error/{name}": float(e) for name, e in zip(("p_y", "p_z", "theta_y", "theta_z"), estimate - truth)}
    scalars["progress_m"] = follower.progress()
    extra = episode.task.record_frame(episode)
    scalars.update(extra.pop("scalars", {}))
    recorder.log(
        scene.time,
        scene.data,
        readings=follower.counts[-1],
        labels=truth,
        estimate=estimate,
        force=follower.forces[-1],
        capsules=scene.limb_capsules_world(),
        scalars=scalars,
        **extra,
    )
