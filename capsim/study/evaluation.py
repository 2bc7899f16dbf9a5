"""Algorithm 2's study: the paper's trials of a task for several participants, estimators and
seeds, summarised into results.json, results.md (beside the paper's numbers) and figures.

`python -m capsim.evaluate` (`capsim.evaluate`) is the command over `Args` and `evaluate`; its
docstring describes the options and the outputs. `check` runs the checks of `evaluate` that come
before anything is written (the sweep runs them for every cell before it starts).

Once per process: the fault specification is parsed when `Args` is built (`Args.faults`, the
`Fault` objects every trial is given); a checkpoint is loaded on its first use and kept
(`capsim.learning.estimators.load_checkpoint`), so a run loads it once in the parent and at most
once in each worker process.

The outputs are written as a set (`capsim.fileio.atomic_write_set`): on an error while writing
them (a full disk) none of this run's results.json, trials.json, timings.json, results.md and
figures remain, and those of an older run in the same --out stay as they were. Once the new set
is in place, an older run's figure that this run did not draw (another scenario's) is removed.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from capsim import fileio, resources
from capsim.errors import ConfigurationError
from capsim.learning.estimators import (
    BASELINES,
    ESTIMATORS,
    TRAINED,
    PoseEstimator,
    make_estimator,
)
from capsim.loop.faults import Fault, FaultError, parse_faults
from capsim.loop.follow import SensorModel
from capsim.loop.policy import LoopOptions
from capsim.loop.task import World
from capsim.loop.trial import SCENARIOS, TASKS, check_sensor, run_trial
from capsim.processes import die_with_parent, ordered_results, stop_workers
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor
from capsim.study.report import FIGURES, draw_figures, report
from capsim.world import human, tissue, washcloth
from capsim.world.powder import MIN_PRESSURE
from capsim.world.robot import DEFAULT_GAINS
from capsim.world.scene import SLEEVE_RADIUS

__all__ = ["DESCRIPTION", "OUTPUTS", "PROG", "Args", "check", "evaluate", "one_thread", "summarise"]

PROG = "python -m capsim.evaluate"
DESCRIPTION = ("Algorithm 2 closed loop: the paper's dressing or bathing trials, the table beside the paper's "
               "numbers in OUT/results.md. The default, the paper's 4 participants x 2 trials per scenario, takes "
               "about 2-4 minutes for dressing (24 trials) on one core; --participants 1 --trials 1 about 15-30 s.")

MAX_TRIALS = 1000
"""Upper bound of --trials (per participant): the paper runs 2, and 1000 x 4 participants x 3
scenarios is days of one core; checked before anything is written."""
MAX_WORKERS = 256
"""Upper bound of --workers."""
OUTPUTS = ("results.json", "trials.json", "timings.json", "results.md", *FIGURES)
"""The set of files a run writes into --out (besides recordings/)."""

# Many trials --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Args:
    """Arguments of `python -m capsim.evaluate`."""

    task: str
    """dressing (static, vertical, lateral) or bathing (leg, arm)."""
    scenarios: tuple[str, ...] = ()
    """Scenarios to run, by name or as comma lists (default: all of the task's)."""
    participants: int = 4
    """How many of the evaluation participants (capsim.world.human.EVALUATION_PARTICIPANTS), 1-4."""
    trials: int = 2
    """Seeded trials per participant."""
    model: Path | None = None
    """Estimator checkpoint; default the shipped one for the task's sensor cover (assets/)."""
    out: Path | None = None
    """Output folder; default runs/evaluate-<task>."""
    record: bool = False
    """Write one rerun recording (.rrd) per trial."""
    workers: int = 1
    """Processes running trials at once; results do not depend on it."""
    estimator: str = "model"
    """model, baseline (height only), ground-truth, open-loop or likelihood (`capsim.learning.estimators`)."""
    baselines: bool = False
    """Also run the height-only baseline and the open-loop line for the same table."""
    seed: int = 0
    """Seed of the motions and the readout noise (non-negative)."""
    motion_period: float = human.MOTION_PERIOD
    """Period (s) of the scripted arm motion's main sinusoid (`capsim.world.human.MOTION_PERIOD`)."""
    drift_pin: float = ReadoutConfig().drift_std_counts
    """Standard deviation (counts) of each pin's own readout drift."""
    drift_gain: float = ReadoutConfig().gain_drift_std
    """Standard deviation (fraction of the reading) of the drift common to all pins."""
    sleeve_radius: float = SLEEVE_RADIUS
    """Radius (m) of the gown sleeve's opening."""
    cloth_modulus: float = washcloth.COMPRESSIVE_MODULUS
    """Compressive modulus (Pa) of the bathing washcloth."""
    cloth_thickness: float = washcloth.THICKNESS
    """Uncompressed thickness (m) of the bathing washcloth."""
    tissue_modulus: float = tissue.MODULUS
    """Effective modulus (Pa) of the limbs' soft tissue under the bathing washcloth."""
    wipe_pressure: float = MIN_PRESSURE
    """Cloth contact pressure (Pa) that wipes powder off (bathing success; 0: any touch)."""
    arm_gains: str = DEFAULT_GAINS
    """Gain set of the arm's joint PIDs (capsim.world.robot.ARM_GAINS): lab, lab-low, pr2 or soft-pd."""
    loop_off: tuple[str, ...] = ()
    """Loop options switched off for an ablation (`capsim.loop.policy.LOOP_OPTIONS`)."""
    fault: tuple[str, ...] = ()
    """Faults injected into every trial, NAME[:key=value,...] (repeatable; `capsim.loop.faults`): dropout, stuck,
    saturate, emi, drift-step, jerk."""
    faults: tuple[Fault, ...] = field(init=False, repr=False, compare=False)
    """`fault` parsed (once, here): what every trial is given."""

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ConfigurationError(f"unknown task {self.task!r}; expected one of {', '.join(TASKS)}")
        scenarios = tuple(n for s in self.scenarios for n in s.split(",") if n) or TASKS[self.task]
        unknown = [s for s in scenarios if s not in TASKS[self.task]]
        if unknown:
            raise ConfigurationError(
                f"unknown {self.task} scenario {unknown[0]!r}; expected one of {', '.join(TASKS[self.task])}"
            )
        object.__setattr__(self, "scenarios", tuple(s for s in TASKS[self.task] if s in scenarios))
        for name, low, high in (("participants", 1, len(human.EVALUATION_PARTICIPANTS)), ("trials", 1, MAX_TRIALS),
                                ("workers", 1, MAX_WORKERS), ("seed", 0, 2**63 - 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low or value > high:
                raise ConfigurationError(f"--{name} must be an integer {low}-{high}, got {value!r}")
        try:
            object.__setattr__(self, "faults", parse_faults(self.fault))
        except FaultError as error:
            raise ConfigurationError(f"--fault: {error}") from None
        if self.estimator not in ESTIMATORS:
            raise ConfigurationError(f"unknown estimator {self.estimator!r}; expected one of {', '.join(ESTIMATORS)}")
        try:
            self.world
        except ValueError as error:
            raise ConfigurationError(str(error)) from None
        if self.out is None:
            object.__setattr__(self, "out", Path("runs") / f"evaluate-{self.task}")
        object.__setattr__(self, "out", Path(self.out))

    @property
    def world(self) -> World:
        """The world the trials run in."""
        readout = ReadoutConfig(drift_std_counts=self.drift_pin, gain_drift_std=self.drift_gain)
        return World(motion_period_s=self.motion_period, readout=readout, sleeve_radius_m=self.sleeve_radius,
                     loop=LoopOptions.without(*self.loop_off), cloth_modulus_pa=self.cloth_modulus,
                     cloth_thickness_m=self.cloth_thickness, tissue_modulus_pa=self.tissue_modulus,
                     wipe_pressure_pa=self.wipe_pressure,
                     arm_gains=self.arm_gains)

    @property
    def cover(self) -> str:
        """The sensor cover of the task."""
        return SCENARIOS[self.scenarios[0]].task.cover

    @property
    def model_path(self) -> Path:
        """The checkpoint to load."""
        return Path(self.model) if self.model is not None else resources.model_file(self.cover)

    @property
    def estimators(self) -> tuple[str, ...]:
        """The main estimator and, with --baselines, the baselines."""
        extra = tuple(b for b in BASELINES if b != self.estimator) if self.baselines else ()
        return (self.estimator, *extra)

    @property
    def config(self) -> dict:
        """results.json's record of the run: every option but --out and --workers (which do not change
        the results), the faults as parsed, the model as named and the participants' names."""
        options = {f: v for f, v in asdict(self).items() if f not in ("out", "workers", "model", "faults")}
        return {**options, "fault": [f.describe() for f in self.faults],
                "model": str(self.model or Path("assets") / resources.DEFAULT_MODELS[self.cover])
                if set(TRAINED) & set(self.estimators) else None,
                "participant_names": list(human.EVALUATION_PARTICIPANTS[: self.participants])}


def _estimator(name: str, args: Args) -> PoseEstimator:
    return make_estimator(name, model=args.model_path, cover=args.cover, desired=SCENARIOS[args.scenarios[0]].task.desired,
                          readout=args.world.readout)


def check(args: Args, sensor: SensorModel | None = None) -> None:
    """What `evaluate` checks before it writes anything, beyond `Args`' own checks: the sensor model
    evaluates (its fitted fast path is there and readable) and every estimator can be built (the
    checkpoint loads, for this window and sensor cover). ConfigurationError otherwise."""
    check_sensor(Sensor(cover=args.cover) if sensor is None else sensor)
    for name in args.estimators:
        _estimator(name, args)


def _job(job: dict) -> dict:
    args: Args = job["args"]
    sensor = job["sensor"] if job["sensor"] is not None else Sensor(cover=args.cover)
    return run_trial(SCENARIOS[job["scenario"]], job["participant"], job["trial"],
                     _estimator(job["estimator"], args), sensor=sensor, seed=args.seed, record=job["record"],
                     world=args.world, faults=args.faults)


def _init_worker() -> None:
    """A pool worker: one torch thread, and it ends with its parent (`capsim.processes`)."""
    die_with_parent()
    one_thread()


def one_thread() -> None:
    """One torch thread: a trial estimates one window at a time, which more threads only slow down."""
    import torch

    torch.set_num_threads(1)


def evaluate(args: Args, *, sensor: SensorModel | None = None, progress: bool = True) -> dict:
    """Run every trial of every estimator, write the outputs (`OUTPUTS`) to args.out as a set and
    return results.json's dict.

    `sensor` replaces the task's `Sensor(cover=...)` (a stand-in for tests); with workers > 1 it
    must be picklable.
    """
    check(args, sensor)
    _prepare_out(args)
    jobs = [
        dict(args=args, sensor=sensor, estimator=estimator, scenario=scenario, participant=participant, trial=trial,
             record=(args.out / "recordings" / f"{scenario}_{estimator}_{participant}_trial{trial}.rrd")
             if args.record else None)
        for estimator in args.estimators
        for scenario in args.scenarios
        for participant in human.EVALUATION_PARTICIPANTS[: args.participants]
        for trial in range(args.trials)
    ]
    started = time.perf_counter()
    bar = tqdm(total=len(jobs), unit="trial", desc=f"evaluate {args.task}", disable=not progress)
    try:
        if args.workers == 1:
            trials = []
            for job in jobs:
                trials.append(_job(job))
                bar.update()
        else:
            pool = ProcessPoolExecutor(min(args.workers, len(jobs)), initializer=_init_worker)
            try:
                trials = []
                for result in ordered_results([pool.submit(_job, job) for job in jobs]):
                    trials.append(result)
                    bar.update()
            except BaseException:  # interrupted or failed: the workers go now, not after their trials
                stop_workers(pool)
                raise
            pool.shutdown()
    finally:
        bar.close()
    wall = time.perf_counter() - started
    timings = {"wall_time_s": wall, "trials": [
        {key: t["metrics"][key] for key in ("scenario", "estimator", "participant", "trial")} | {"wall_s": t["metrics"].pop("wall_s")}
        for t in trials]}

    tables = {name: summarise([t for t in trials if t["metrics"]["estimator"] == name], args.scenarios)
              for name in args.estimators}
    results = {"scenarios": tables[args.estimator], "estimator": args.estimator, "config": args.config}
    if len(args.estimators) > 1:
        results["baselines"] = {name: {"scenarios": tables[name]} for name in args.estimators[1:]}
    results = _clean(results)
    outputs = {"results.json": fileio.json_text(results), "trials.json": fileio.json_text(_clean([t["metrics"] for t in trials])),
               "timings.json": fileio.json_text(_clean(timings)), "results.md": report(results),
               **draw_figures([t for t in trials if t["metrics"]["estimator"] == args.estimator])}
    try:
        fileio.atomic_write_set({args.out / name: content for name, content in outputs.items()})
        for name in set(OUTPUTS) - set(outputs):
            (args.out / name).unlink(missing_ok=True)
    except OSError as error:
        raise ConfigurationError(f"cannot write the results into --out {args.out}: {error.strerror or error}") from None
    return results


def _prepare_out(args: Args) -> None:
    """Create --out (and recordings/), removing the temporary files an interrupted run left there
    (`capsim.fileio.remove_temporary_files`); a
    file in its place or a folder that cannot be written is a ConfigurationError."""
    out = args.out
    if out.exists() and not out.is_dir():
        raise ConfigurationError(f"--out {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        if args.record:
            (out / "recordings").mkdir(exist_ok=True)
        fileio.remove_temporary_files(out)
        probe = out / f".write-test-{os.getpid()}.tmp"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise ConfigurationError(f"cannot write into --out {out}: {error.strerror or error}") from None


def _clean(value):
    """JSON-safe: NaN and infinity become null, tuples lists."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def summarise(trials: list[dict], names: Sequence[str]) -> dict:
    """Per scenario: trials, successes and the means of the trial metrics (module docstring)."""
    out = {}
    for name in names:
        rows = [t for t in trials if t["metrics"]["scenario"] == name]
        metrics = [t["metrics"] for t in rows]

        def mean(key: str) -> float:
            values = np.array([m[key] for m in metrics if key in m], dtype=float)
            return float(np.nanmean(values)) if np.isfinite(values).any() else math.nan

        distances = np.concatenate([t["series"]["distance_m"] for t in rows]) if rows else np.zeros(0)
        summary = {
            "trials": len(rows),
            "successes": sum(m["success"] for m in metrics),
            "force_stops": sum(m["force_stop"] for m in metrics),
            "std_distance_cm": 100 * float(distances.std()) if len(distances) else math.nan,
            "max_force_n": max((m["max_force_n"] for m in metrics), default=math.nan),
            "peak_force_n": max((m["peak_force_n"] for m in metrics), default=math.nan),
            "faults_detected": sum(m["fault_detected"] for m in metrics),
        }
        for key in ("mean_distance_cm", "mean_height_cm", "mean_abs_py_cm", "mean_abs_true_py_cm", "mean_force_n",
                    "mae_p_y_cm", "mae_p_z_cm", "mae_theta_y_deg", "mae_theta_z_deg", "duration_s", "progress_cm",
                    "detection_latency_s"):
            summary[key] = mean(key)
        if SCENARIOS[name].task.name == "dressing":
            summary["snags"] = sum(m.get("snagged", False) for m in metrics)
            summary["slipped"] = sum(m.get("slipped", False) for m in metrics)
        else:
            summary["powder_remaining"] = mean("powder_remaining")
            summary["powder_fraction_removed"] = mean("powder_fraction_removed")
            summary["cloth_contact_fraction"] = mean("cloth_contact_fraction")
            summary["stalls"] = sum(m.get("stalled", False) for m in metrics)
            for curve in ("powder_removed_at_pa", "powder_removed_by_arc_cm"):
                summary[curve] = {key: float(np.mean([m[curve][key] for m in metrics]))
                                  for key in (metrics[0][curve] if metrics else ())}
            summary["powder_removed_by_band_cm"] = {band: {key: float(np.mean(
                [m["powder_removed_by_band_cm"][band][key] for m in metrics])) for key in thresholds}
                for band, thresholds in (metrics[0]["powder_removed_by_band_cm"].items() if metrics else ())}
        out[name] = summary
    return out
