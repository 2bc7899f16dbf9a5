"""Algorithm 1 in simulation: one limb location's stream of readings and labels (`collect_location`).

The command `python -m capsim.collect` (`capsim.collect`) runs it over the six locations.

The robot holds the sensor over one limb location at a time and moves it, without stopping, from
target to target; every 100 Hz sample stores the six Teensy counts and the label y_t of the sensor
pose measured from the robot's forward kinematics. `capsim.learning.dataset` stores the streams and builds
the windows (h = 50) on the fly.

Locations: wrist, forearm, upper_arm of the arm in posture collection_arm, ankle, shin, knee of the
leg in collection_leg (`capsim.world.scene.COLLECTION_LOCATIONS`), of the training subject by default.

Targets and labels. The location's frame y = 0 is the sensor resting on the limb: x along the axis
of the capsule under it, z the upward normal, the electrode face touching the capsule's surface
(`scene.location_pose` at height 0). A label-space point y = (p_y, p_z, theta_y, theta_z) is the
sensor pose origin @ [Ry(theta_y) Rz(theta_z) | (0, p_y, p_z)]. The label of a sample is
`human.sensor_label` of the actual sensor pose against that capsule alone (its axis extended), so
the label of the pose of y is y itself: the paper's label, the pose relative to the limb segment
at the location. (Against the whole chain the ankle's labels would follow the foot's axis, 60 deg
up, over most of S, and those of the wrist and knee would ramp to the neighbour's radius.) The
sensor sees all the limb's capsules. Each iteration draws y_T uniformly in S (p_y in [-10, 10] cm,
p_z in [0, 15] cm, theta_y and theta_z in [-pi/8, pi/8]), a translation speed in [3, 10] cm/s and
a rotation speed in [pi/20, pi/8] rad/s, as a pure function of (seed, location, iteration).

Motion rule. The command moves in label space on the straight line from the previous target to
y_T: (p_y, p_z) at the translation speed and (theta_y, theta_z) at the rotation speed (Euclidean
norms), each holding once it arrives; the iteration ends when both have arrived, after
max(|dp| / v_p, |dtheta| / v_theta), and the next starts at once from there.

Rigid limb (a deviation from the paper's soft one). The electrode plate must not cut into a
capsule, so the commanded pose is kept at least LIFT_CLEARANCE (5 mm) from the limb: a target, the
start pose and every 10 Hz command along the line whose plate clearance (`plate_clearance`, with
the capsules in the sensor frame) would be smaller are lifted along the limb normal (p_z) until it
is 5 mm. Stored targets are the lifted ones; they stay in S. The robot lags its command and its
collision avoidance keeps 5 mm too, yet a sample may come closer than the sensor model's validity
limit (SENSOR_CLEARANCE, 4 mm). Such a sample keeps its forward-kinematics label; its reading is
computed with the limb moved back along the sensor normal to the limit (the reading saturates
there, as a soft limb under the plate would), and it is counted in the location's statistics.

Robot. Each control period (0.1 s, 10 Hz) the `Controller` gets the command for the end of the
period and takes one mink differential-IK step; the compliant position actuators ramp to it over
the period while the physics runs at 500 Hz. Its force monitor (10 N) stays on: when the lagging
arm presses on the rigid limb hard enough to trip it, the arm holds where it is (a safety stop)
and the collection goes on from there at the next control period; the stops are counted
(`force_stops`). Sample j is the state after (j + 1) 10 ms steps; it belongs to the iteration
whose command segment holds its time t (ends[i] < t <= ends[i + 1]). The tracking error is
measured at the end of every control period, between the commanded sensor pose and the actual one.

The wet cloth. With a wet-cloth sensor the scene carries the washcloth flex of the bathing trials
(`capsim.world.washcloth`), laid flat under the plate at the start: where it touches the skin it
pushes back on the compliant arm, which then lags its command more, and the labels stay the
forward kinematics.

Readings: the sensor fast path (`Sensor.capacitance`, floating mode) on the capsules in the
sensor frame, evaluated in batches, then one seeded `Teensy` per location stream (seed from
(seed, location)). Its noise runs on across the stream; its drifts are drawn afresh from their
stationary distribution at the first sample of every trajectory (`Teensy.redraw_drift`), so the
training set spans as many drift states as trajectories (3000), as readings taken at many times
would, instead of the ~20 that 105 minutes of a 300 s drift hold. Over one trajectory (~2 s)
the drift is nearly constant, as it is over a trial; a window that straddles two trajectories
sees a step along the drift directions only.

Storage, resume and determinism. Each location is one job (--workers runs several at once); it
simulates its stream from the start and stores it in parts of --chunk iterations
(`dataset.write_part`, atomic). A location's data depend only on (seed, location, configuration),
never on the worker count. An interrupted run is resumed by running the same command: a location
replays its stored chunks (the physics and controller, without the sensor; the readout is
advanced by the same number of frames, whose random draws do not depend on the capacitance),
checks that the replayed labels equal the stored ones bit for bit, and continues with the first
missing chunk. So nothing is stored twice or lost, and the robot state at a chunk boundary is
exactly that of an uninterrupted run. Just before a location's last part, DIR/<location>.stats.json
records its statistics (lifts, clearance, clamped samples, tracking error, force, force stops).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capsim import constants, fileio
from capsim.constants import CONTROL_PERIOD, SAMPLE_RATE_HZ, TARGET_HIGH, TARGET_LOW
from capsim.geometry import label_pose, pose_error
from capsim.learning import dataset
from capsim.sensing import limb_samples
from capsim.sensing.layout import plate_clearance
from capsim.sensing.readout import ReadoutConfig, Teensy
from capsim.sensing.sensor import Sensor
from capsim.world import human, traversal
from capsim.world import scene as scenes
from capsim.world.control import Controller
from capsim.world.ik import solve_ik

__all__ = [
    "LIFT_CLEARANCE",
    "LOCATIONS",
    "POSTURES",
    "ROTATION_SPEED",
    "SENSOR_BATCH",
    "SENSOR_CLEARANCE",
    "TRANSLATION_SPEED",
    "CollectionError",
    "CommandPath",
    "Site",
    "clamped",
    "collect_location",
    "draw_iteration",
    "stats_path",
    "stored_iterations",
]

LOCATIONS: tuple[str, ...] = traversal.LIMB_LOCATIONS["arm"] + traversal.LIMB_LOCATIONS["leg"]
POSTURES = {"arm": "collection_arm", "leg": "collection_leg"}

TRANSLATION_SPEED = (0.03, 0.10)
"""Range of the translation speed [m/s]."""
ROTATION_SPEED = (np.pi / 20, np.pi / 8)
"""Range of the rotation speed [rad/s]."""
LIFT_CLEARANCE = 0.005
"""Smallest plate-to-limb clearance of a commanded pose [m]."""
SENSOR_CLEARANCE = limb_samples.TRAINING_RANGES.gap[0]
"""Smallest clearance the sensor fast path was fitted for [m] (4 mm)."""
"""Seconds between IK steps (10 Hz)."""
SAMPLES_PER_TICK = round(CONTROL_PERIOD * SAMPLE_RATE_HZ)
SENSOR_BATCH = 256
"""Samples per call of the sensor model."""

_TARGETS, _READOUT = 0, 1  # random streams


class CollectionError(RuntimeError):
    """The simulated collection cannot go on (unreachable location, stopped arm, changed data)."""


# Geometry ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Site:
    """A collection location: its name, the world pose (4, 4) of its frame y = 0 and the limb (M, 7), world."""

    name: str
    origin: np.ndarray
    capsules: np.ndarray

    def sensor_pose(self, y: np.ndarray) -> np.ndarray:
        """World poses (..., 4, 4) of the sensor at label-space points y (..., 4)."""
        return self.origin @ label_pose(y)

    def in_sensor_frame(self, poses: np.ndarray) -> np.ndarray:
        """The limb's capsules (..., M, 7) in the sensor frames of world poses (..., 4, 4)."""
        rotation, origin = poses[..., None, :3, :3], poses[..., None, :3, 3]
        out = np.empty((*poses.shape[:-2], *self.capsules.shape))
        for k in (0, 3):
            offset = self.capsules[:, k : k + 3] - origin
            out[..., k : k + 3] = np.einsum("...i,...ij->...j", offset, rotation)
        out[..., 6] = self.capsules[:, 6]
        return out

    def clearance(self, y: np.ndarray) -> np.ndarray:
        """Plate-to-limb clearance (...) [m] of the sensor at label-space points y (..., 4)."""
        return plate_clearance(self.in_sensor_frame(self.sensor_pose(y))).min(axis=-1)

    def lift(self, y: np.ndarray) -> np.ndarray:
        """y (..., 4) with p_z raised where needed until the plate clears the limb by LIFT_CLEARANCE.

        The secant method on p_z, to within 0.1 micrometre above the clearance; the clearance grows
        at most as fast as p_z (it is a distance), so the first step never overshoots.
        """
        y = np.array(y, dtype=float)
        flat = y.reshape(-1, 4)
        gap = self.clearance(flat) - LIFT_CLEARANCE
        rows = np.flatnonzero(gap < 0.0)
        z0, g0 = flat[rows, 1], gap[rows]
        z1 = z0 - g0
        for _ in range(60):
            if not len(rows):
                return y
            trial = flat[rows]
            trial[:, 1] = z1
            g1 = self.clearance(trial) - LIFT_CLEARANCE
            done = (g1 >= 0.0) & (g1 < 1e-7)
            flat[rows[done], 1] = z1[done]
            slope = np.where(z1 != z0, (g1 - g0) / np.where(z1 != z0, z1 - z0, 1.0), 1.0)
            step = -g1 / np.clip(slope, 0.02, 1.0) + np.where(g1 < 0.0, 1e-8, 0.0)
            rows, z0, g0, z1 = rows[~done], z1[~done], g1[~done], (z1 + step)[~done]
        raise CollectionError(f"{self.name}: cannot lift the poses {flat[rows]} clear of the limb")


# Targets and the commanded path -------------------------------------------------------------


def draw_iteration(seed: int, location: str, iteration: int) -> tuple[np.ndarray, np.ndarray]:
    """The target y_T (4,) drawn uniformly in S and the speeds (translation m/s, rotation rad/s) of one
    iteration: a pure function of (seed, location, iteration)."""
    rng = np.random.default_rng([_TARGETS, seed, LOCATIONS.index(location), iteration])
    target = rng.uniform(TARGET_LOW, TARGET_HIGH)
    return target, np.array([rng.uniform(*TRANSLATION_SPEED), rng.uniform(*ROTATION_SPEED)])


class CommandPath:
    """The commanded motion in label space: straight lines start -> targets[0] -> targets[1] -> ...

    Translation (p_y, p_z) and rotation (theta_y, theta_z) each move at their iteration's speed
    and hold once they arrive; iteration i spans the times (ends[i], ends[i + 1]].
    """

    def __init__(self, start: np.ndarray, targets: np.ndarray, speeds: np.ndarray):
        self.points = np.vstack([start, targets])
        self.delta = np.diff(self.points, axis=0)
        self.translation_time = np.linalg.norm(self.delta[:, :2], axis=1) / speeds[:, 0]
        self.rotation_time = np.linalg.norm(self.delta[:, 2:], axis=1) / speeds[:, 1]
        self.ends = np.concatenate([[0.0], np.cumsum(np.maximum(self.translation_time, self.rotation_time))])

    @property
    def duration(self) -> float:
        """Seconds from the start to the last target."""
        return float(self.ends[-1])

    def iteration(self, t: np.ndarray | float) -> np.ndarray:
        """Iteration of time(s) t: i with ends[i] < t <= ends[i + 1] (0 at t = 0, the last one after the end)."""
        return np.clip(np.searchsorted(self.ends, t, side="left") - 1, 0, len(self.delta) - 1)

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """Commanded label-space point(s) (..., 4) at time(s) t, before any lift."""
        i = self.iteration(t)
        elapsed = np.asarray(t, dtype=float) - self.ends[i]
        fraction_p = np.minimum(1.0, elapsed / np.maximum(self.translation_time[i], 1e-12))
        fraction_r = np.minimum(1.0, elapsed / np.maximum(self.rotation_time[i], 1e-12))
        fraction = np.stack([fraction_p, fraction_p, fraction_r, fraction_r], axis=-1)
        return self.points[i] + fraction * self.delta[i]


# Simulation of one location -----------------------------------------------------------------


class _Robot:
    """The arm following precomputed 10 Hz commands (label space, lifted) over a Site, sampled at 100 Hz.

    commands[k] is the pose for the end of control period k: the IK target set at its start.
    `run` steps on and records; `take` returns and clears what was recorded.
    """

    def __init__(self, scene: scenes.Scene, site: Site, commands: np.ndarray):
        self.scene, self.site, self.commands = scene, site, commands
        self.command_poses = site.sensor_pose(commands)
        self.controller = Controller(scene, control_period=CONTROL_PERIOD)
        self.samples = 0
        self.force_stops = 0
        self._poses: list[np.ndarray] = []
        self._periods: list[tuple[int, int, float, float, float]] = []

    def run(self, until: float) -> None:
        """Step to the last sample at or before time `until`, recording the sensor pose of every sample
        and, at the end of each control period, the tracking error (m, rad) and the force on the tool."""
        while (self.samples + 1) / SAMPLE_RATE_HZ <= until:
            period = self.samples // SAMPLES_PER_TICK
            if self.samples % SAMPLES_PER_TICK == 0:
                self.controller.set_target(self.command_poses[period])
            self.controller.step(1.0 / SAMPLE_RATE_HZ)
            if self.controller.halted:  # a safety stop: the arm holds where it is, then goes on
                self.force_stops += 1
                self.controller.monitor.reset()
            self.samples += 1
            self._poses.append(self.scene.sensor_pose())
            if self.samples % SAMPLES_PER_TICK == 0:
                errors = pose_error(self._poses[-1], self.command_poses[period])
                self._periods.append((len(self._poses) - 1, period, *errors, np.linalg.norm(self.scene.ft_force())))

    def take(self) -> dict[str, np.ndarray]:
        """The recorded sensor poses (T, 4, 4) and, per control period ended: the sample index within
        them, the tracking errors (m, rad), the command (label space) and the force magnitude (N)."""
        periods = np.array(self._periods).reshape(-1, 5)
        out = {
            "poses": np.array(self._poses).reshape(-1, 4, 4),
            "period_ends": periods[:, 0].astype(np.int64),
            "tracking": periods[:, 2:4],
            "commands": self.commands[periods[:, 1].astype(np.int64)],
            "force": periods[:, 4],
        }
        self._poses, self._periods = [], []
        return out


def _period_ends(duration: float) -> np.ndarray:
    """End times of the control periods of a stream of `duration` seconds, the last clipped to it."""
    periods = int(duration * SAMPLE_RATE_HZ) // SAMPLES_PER_TICK + 1
    return np.minimum(np.arange(1, periods + 1) * SAMPLES_PER_TICK / SAMPLE_RATE_HZ, duration)


def clamped(capsules: np.ndarray) -> np.ndarray:
    """Capsules (T, M, 7) of the samples closer than SENSOR_CLEARANCE moved along -z to that limit.

    The shift is the smallest that clears the plate, found by doubling and bisection: moving
    down clears a limb that presses on the plate's edge only slowly, so a fixed-point step
    can fall short.
    """
    need = SENSOR_CLEARANCE - plate_clearance(capsules).min(axis=1)
    close = np.flatnonzero(need > 0)
    if not len(close):
        return capsules
    near = capsules[close]

    def clearance(shift: np.ndarray) -> np.ndarray:
        moved = near.copy()
        moved[:, :, [2, 5]] -= shift[:, None, None]
        return plate_clearance(moved).min(axis=1)

    low, high = np.zeros(len(near)), need[close]
    for _ in range(40):
        short = clearance(high) < SENSOR_CLEARANCE
        if not short.any():
            break
        high[short] *= 2.0
    for _ in range(40):
        mid = 0.5 * (low + high)
        clear = clearance(mid) >= SENSOR_CLEARANCE
        low, high = np.where(clear, low, mid), np.where(clear, mid, high)
    out = capsules.copy()
    out[close, :, 2] -= high[:, None]
    out[close, :, 5] -= high[:, None]
    return out


def _capacitance(sensor, capsules: np.ndarray) -> np.ndarray:
    """Sensor readings (T, 6) in farads, SENSOR_BATCH samples per call."""
    blocks = [sensor.capacitance(capsules[i : i + SENSOR_BATCH]) for i in range(0, len(capsules), SENSOR_BATCH)]
    return np.concatenate(blocks) if blocks else np.zeros((0, 6))


def _read_trajectories(teensy: Teensy, capacitance: np.ndarray, iteration: np.ndarray) -> np.ndarray:
    """Counts (T, 6) of consecutive samples (T, 6 farads) whose trajectories are `iteration` (T,):
    the drifts are redrawn at the first sample of each trajectory."""
    starts = np.flatnonzero(np.diff(iteration, prepend=-1))
    parts = []
    for part in np.split(capacitance, starts[1:]):
        teensy.redraw_drift()
        parts.append(teensy.read_batch(part))
    return np.concatenate(parts) if parts else np.zeros((0, 6), dtype=np.int64)


def stored_iterations(out: Path, location: str, iterations: int, chunk: int) -> int:
    """Iterations 0 .. n-1 of `location` already stored as parts of `chunk` iterations; n."""
    ranges = dataset.stored_ranges(out, location)
    expected = [(a, min(a + chunk, iterations)) for a in range(0, iterations, chunk)][: len(ranges)]
    if ranges != expected:
        raise ValueError(f"{out / location} holds parts {ranges} that this collection did not write; use a new folder")
    return ranges[-1][1] if ranges else 0


class _Tally:
    """A location's clearance, tracking and force statistics, gathered chunk by chunk (tracking error
    and force at the end of every control period, clearance at every sample)."""

    def __init__(self) -> None:
        self.clearance: list[np.ndarray] = []
        self.tracking: list[np.ndarray] = []
        self.lag: list[np.ndarray] = []
        self.force: list[np.ndarray] = []

    def add(self, motion: dict[str, np.ndarray], labels: np.ndarray, clearance: np.ndarray) -> None:
        self.clearance.append(clearance)
        self.tracking.append(motion["tracking"])
        self.lag.append(labels[motion["period_ends"]] - motion["commands"])
        self.force.append(motion["force"])

    def summary(self) -> dict:
        clearance, tracking = np.concatenate(self.clearance), np.concatenate(self.tracking)
        return {
            "clearance": {"limit_m": SENSOR_CLEARANCE, "min_m": float(clearance.min()),
                          "samples_below_limit": int(np.sum(clearance < SENSOR_CLEARANCE))},
            "tracking": {
                "position_error_m": _spread(tracking[:, 0]),
                "rotation_error_rad": _spread(tracking[:, 1]),
                "label_minus_command_mean_abs": np.abs(np.concatenate(self.lag)).mean(axis=0).tolist(),
            },
            "max_force_n": float(np.concatenate(self.force).max()),
        }


def _spread(values: np.ndarray) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "p95": float(np.percentile(values, 95)), "max": float(np.max(values))}


def stats_path(out: Path, location: str) -> Path:
    """Where a location's statistics are stored."""
    return Path(out) / f"{location}.stats.json"


def collect_location(
    out: Path,
    location: str,
    *,
    iterations: int,
    seed: int,
    person: str = "training",
    chunk: int = 25,
    sensor=None,
    readout: ReadoutConfig = ReadoutConfig(),
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Collect (or finish collecting) one location's stream into the dataset folder `out`.

    `sensor` has `capacitance(capsules (T, M, 7)) -> (T, 6)` farads (default `Sensor("gown")`);
    `progress(1)` is called as each new iteration's motion ends (its part is stored with its chunk).
    Returns the location's statistics (also stored in `stats_path(out, location)`).
    """
    out = Path(out)
    sensor = Sensor(cover="gown") if sensor is None else sensor
    stored = stored_iterations(out, location, iterations, chunk)
    limb = "arm" if location in traversal.LIMB_LOCATIONS["arm"] else "leg"
    try:
        # The wet cloth rides on the plate as in the trials, pushing back where it touches the skin.
        scene = scenes.build_scene(person, POSTURES[limb], cover="wet_cloth" if getattr(sensor, "cover", None) == "wet_cloth" else "none")
    except ValueError as error:
        raise CollectionError(f"{location}: {error}") from error
    capsules = scene.limb_capsules_world()
    site = Site(location, traversal.location_pose(capsules, location, 0.0), capsules)
    index = traversal.COLLECTION_LOCATIONS[location][0]
    segment = capsules[index : index + 1]  # the capsule under the sensor: labels are relative to it
    draws = [draw_iteration(seed, location, i) for i in range(iterations)]
    drawn, speeds = np.array([d[0] for d in draws]), np.array([d[1] for d in draws])
    start, targets = site.lift(np.zeros(4)), site.lift(drawn)
    path = CommandPath(start, targets, speeds)
    wanted = path.at(_period_ends(path.duration))
    commands = site.lift(wanted)
    ik = solve_ik(scene.ik_model, site.sensor_pose(start))
    if not ik.converged:
        raise CollectionError(
            f"the arm cannot reach the {location} of {person}: {ik.position_error * 1000:.1f} mm, "
            f"{ik.rotation_error:.3f} rad from the start pose"
        )
    scene.set_joint_positions(ik.q[scene.arm_qpos_index])
    if scene.cloth is not None:
        scene.cloth.lay_on(scene.data)
    robot = _Robot(scene, site, commands)
    teensy = Teensy(readout, np.random.default_rng([_READOUT, seed, LOCATIONS.index(location)]))

    tally = _Tally()
    for a in range(0, iterations, chunk):
        b = min(a + chunk, iterations)
        for i in range(a, b):
            robot.run(path.ends[i + 1])
            if b > stored and progress is not None:
                progress(1)
        motion = robot.take()
        poses = motion["poses"]
        times = (robot.samples - len(poses) + 1 + np.arange(len(poses))) / SAMPLE_RATE_HZ
        labels = np.array([human.sensor_label(pose, segment) for pose in poses]).reshape(-1, 4)
        iteration = path.iteration(times).astype(np.int32)
        in_sensor = site.in_sensor_frame(poses)
        clearance = plate_clearance(in_sensor).min(axis=-1)
        tally.add(motion, labels, clearance)
        part = out / location / f"{a:06d}-{b:06d}.npz"
        if b <= stored:
            with np.load(part, allow_pickle=False) as data:
                if not np.array_equal(data["labels"], labels):
                    raise CollectionError(f"{part} differs from its replay: other code collected it; use a new folder")
            _read_trajectories(teensy, np.zeros((len(poses), 6)), iteration)
        else:
            readings = _read_trajectories(teensy, _capacitance(sensor, clamped(in_sensor)), iteration)
        if b == iterations:
            lift = {
                "clearance_m": LIFT_CLEARANCE,
                "start_p_z_m": float(start[1]),
                "targets_lifted": int(np.sum(targets[:, 1] > drawn[:, 1])),
                "max_target_lift_m": float(np.max(targets[:, 1] - drawn[:, 1])),
                "commands_lifted_fraction": float(np.mean(commands[:, 1] > wanted[:, 1])),
            }
            fileio.atomic_write_json(stats_path(out, location), {
                "location": location, "iterations": iterations, "samples": robot.samples,
                "windows": max(robot.samples - constants.WINDOW + 1, 0), "robot_time_s": path.duration,
                "lift": lift, **tally.summary(), "force_stops": robot.force_stops,
            })
        if b > stored:
            dataset.write_part(out, location, a, readings, labels, iteration,
                               targets[a:b], speeds[a:b])
    return json.loads(stats_path(out, location).read_text())
