"""One Algorithm 1 recording: `capsim.learning.collection.collect_location` (the module docstring
there says what a location's stream holds, how targets, labels and readings are made, and how a
run resumes) over the chosen locations of one person with one sensor cover, in worker processes,
into one dataset folder (`capsim.learning.dataset`). The folder's meta.json records the
configuration; a rerun with the same arguments resumes, and another configuration in the same
folder is refused. `python -m capsim.collect` is its command line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import queue as queues
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from capsim import fileio
from capsim.constants import CONTROL_PERIOD, COVERS, TARGET_HIGH, TARGET_LOW, Cover
from capsim.errors import ConfigurationError
from capsim.learning import dataset
from capsim.learning.collection import (
    LIFT_CLEARANCE,
    LOCATIONS,
    POSTURES,
    ROTATION_SPEED,
    SENSOR_BATCH,
    SENSOR_CLEARANCE,
    TRANSLATION_SPEED,
    collect_location,
    stats_path,
    stored_iterations,
)
from capsim.processes import die_with_parent, stop_workers
from capsim.sensing.fastpath import surrogate as fastpath
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor
from capsim.world import human, traversal
from capsim.world import scene as scenes

__all__ = ["MAX_ITERATIONS", "Args", "collect"]


MAX_ITERATIONS = 100_000
"""Upper bound of --iterations and --chunk: 200 times the default 500 per location, already weeks
of one core; checked before anything is written."""


@dataclass(frozen=True)
class Args:
    """Arguments of `python -m capsim.collect`."""

    out: Path
    """Dataset folder; created, or resumed if it holds the same configuration."""
    iterations: int = 500
    """Iterations (targets) per location, N."""
    seed: int = 0
    """Seed of the targets, the speeds and the readout noise (non-negative)."""
    cover: Cover = "gown"
    """Sensor cover: gown (dry hospital gown), wet_cloth (wet washcloth) or none (the bare plate)."""
    person: str = "training"
    """Whose limbs are sensed (capsim.world.human.PERSON_NAMES)."""
    locations: tuple[str, ...] = LOCATIONS
    """Limb locations to collect, by name or as comma lists (stored in LOCATIONS order)."""
    workers: int = 1
    """Processes collecting locations at the same time; the data do not depend on it."""
    chunk: int = 25
    """Iterations per stored part: at most this much of a location is lost to an interruption."""

    def __post_init__(self) -> None:
        for name, high in (("iterations", MAX_ITERATIONS), ("workers", 256), ("chunk", MAX_ITERATIONS)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                raise ConfigurationError(f"--{name} must be an integer 1-{high}, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigurationError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if self.cover not in COVERS:
            raise ConfigurationError(f"unknown cover {self.cover!r}; expected one of {', '.join(COVERS)}")
        try:
            human.get_person(self.person)
        except ValueError as error:
            raise ConfigurationError(str(error)) from None
        locations = tuple(n for name in self.locations for n in name.split(",") if n)
        unknown = [name for name in locations if name not in LOCATIONS]
        if unknown or not locations or len(set(locations)) != len(locations):
            raise ConfigurationError(f"--locations must be distinct names from {', '.join(LOCATIONS)}, "
                             f"got {','.join(locations)}")
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "locations", tuple(name for name in LOCATIONS if name in locations))


def _sensor_parameters(sensor, readout: ReadoutConfig) -> dict:
    """The sensor model's settings for the dataset's meta: its fields, the readout and, for `Sensor`,
    a digest of the fitted fast path it evaluates."""
    parameters = {**dataclasses.asdict(sensor), "method": "fast", "mode": "floating",
                  "readout": dataclasses.asdict(readout)}
    if isinstance(sensor, Sensor):
        geometry = fastpath.geometry_name(sensor.cover)
        fastpath.shipped_surrogate(geometry)  # a clear error if it is missing
        parameters["fastpath_sha256"] = hashlib.sha256(fastpath.surrogate_path(geometry).read_bytes()).hexdigest()
    return parameters


def _configuration(args: Args) -> dict:
    return {
        "person": args.person,
        "cover": args.cover,
        "chunk": args.chunk,
        "postures": {name: POSTURES["arm" if name in traversal.LIMB_LOCATIONS["arm"] else "leg"] for name in args.locations},
        "target_low": TARGET_LOW.tolist(),
        "target_high": TARGET_HIGH.tolist(),
        "translation_speed_m_s": list(TRANSLATION_SPEED),
        "rotation_speed_rad_s": list(ROTATION_SPEED),
        "lift_clearance_m": LIFT_CLEARANCE,
        "sensor_clearance_m": SENSOR_CLEARANCE,
        "control_period_s": CONTROL_PERIOD,
        "physics_timestep_s": scenes.TIMESTEP,
        "sensor_batch": SENSOR_BATCH,
    }


_progress_queue = None


def _init_worker(queue) -> None:
    import torch

    die_with_parent()  # a killed collect takes its workers with it (`capsim.processes`)
    global _progress_queue
    _progress_queue = queue
    torch.set_num_threads(1)  # one process per core: threads inside a worker would oversubscribe


def _location_job(kwargs: dict) -> dict:
    return collect_location(**kwargs, progress=_progress_queue.put)


def collect(args: Args, *, sensor=None, progress: bool = True) -> dict:
    """Run (or resume) a collection; returns per-location statistics and this run's timing.

    `sensor` as in `collect_location` (default `Sensor(cover=args.cover)`); it must be a dataclass,
    whose fields go into the metadata. Raises ConfigurationError for an --out holding another
    configuration (or data it did not write) and CollectionError if the simulation cannot go on.
    """
    sensor = Sensor(cover=args.cover) if sensor is None else sensor
    readout = ReadoutConfig()
    try:
        if args.out.exists() and not args.out.is_dir():
            raise ValueError(f"--out {args.out} exists and is not a folder")
        fileio.remove_temporary_files(args.out)
        free_space = readout.counts_per_farad * np.asarray(sensor.capacitance(np.zeros((0, 7))), dtype=float)
        dataset.write_meta(args.out, locations=args.locations, iterations=args.iterations, seed=args.seed,
                           sensor=_sensor_parameters(sensor, readout), free_space_counts=free_space,
                           config=_configuration(args))
        stored = {name: stored_iterations(args.out, name, args.iterations, args.chunk) for name in args.locations}
    except (ValueError, FileNotFoundError) as error:
        raise ConfigurationError(str(error)) from error
    except OSError as error:  # a read-only or full disk
        raise ConfigurationError(f"cannot write into --out {args.out}: {error.strerror or error}") from None
    todo = [name for name in args.locations
            if stored[name] < args.iterations or not stats_path(args.out, name).exists()]
    jobs = [dict(out=args.out, location=name, iterations=args.iterations, seed=args.seed, person=args.person,
                 chunk=args.chunk, sensor=sensor, readout=readout) for name in todo]
    bar = tqdm(total=args.iterations * len(args.locations), initial=sum(stored.values()), unit="it",
               desc="collect", disable=not progress, smoothing=0.05)
    started = time.perf_counter()
    try:
        if args.workers == 1 or len(jobs) <= 1:
            for job in jobs:
                collect_location(**job, progress=bar.update)
        else:
            _run_pool(jobs, min(args.workers, len(jobs)), bar)
    finally:
        bar.close()
    wall = time.perf_counter() - started
    stats = {name: json.loads(stats_path(args.out, name).read_text()) for name in args.locations}
    return {
        "locations": stats,
        "windows": sum(s["windows"] for s in stats.values()),
        "robot_time_s": sum(s["robot_time_s"] for s in stats.values()),
        "collected_iterations": args.iterations * len(args.locations) - sum(stored.values()),
        "wall_time_s": wall,
    }


def _run_pool(jobs: list[dict], workers: int, bar: tqdm) -> None:
    context = multiprocessing.get_context()
    queue = context.Queue()
    executor = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=(queue,))
    try:
        pending = {executor.submit(_location_job, job) for job in jobs}
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            while True:
                try:
                    bar.update(queue.get_nowait())
                except queues.Empty:
                    break
            for future in done:
                future.result()
    except BaseException:  # interrupted or failed: the workers go now, not after their locations
        stop_workers(executor)
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
