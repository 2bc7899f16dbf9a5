"""Collection speed of `python -m capsim.collect`, extrapolated to the full dataset.

Runs a reduced collection (all six locations, --iterations each, --workers processes, the real
sensor fast path) into a temporary folder and reports windows and robot seconds per wall second,
the full default run (6 x 500 iterations, about 630,000 windows) extrapolated from them beside the
10-minute target, the ratio to the paper's 105 minutes of robot time, and each location's tracking
error, clearance and lifts. The scene build and start-up are included, so the extrapolation errs
on the slow side. A single-process breakdown times the per-sample stages outside the physics (the
label and the sensor model, on sensor poses drawn in S). Physics only: MuJoCo stepping the
collection's scene (arm and limb, the arm holding its start) for 20 s in one call; the loop's
ratio is its wall time per robot second per worker against that. Prints a table and writes
experiments/results/bench_collect.json.

    python experiments/bench_collect.py [--iterations 40] [--workers 2] [--cover gown]
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from capsim import constants, fileio
from capsim.constants import CONTROL_PERIOD
from capsim.learning import collection, recording
from capsim.sensing.sensor import Sensor
from capsim.world import control, human, traversal
from capsim.world import scene as scenes

OUT = Path(__file__).parent / "results" / "bench_collect.json"
FULL_ITERATIONS = 500
PAPER_WINDOWS = 630_000
PAPER_ROBOT_MINUTES = 105.0
TARGET_MINUTES = 10.0


def machine() -> str:
    """A one-line description of this machine."""
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def per_sample_costs(cover: str, samples: int = 2048, ik_steps: int = 200) -> dict:
    """Seconds per sample of the label (against the location's capsule, as the collection labels)
    and of the sensor model, on sensor poses drawn in S over the forearm; and seconds of one IK
    step (the arm's control tick, 10 per robot second) towards the first of them."""
    scene = scenes.build_scene("training", "collection_arm", cover="none")
    capsules = scene.limb_capsules_world()
    site = collection.Site("forearm", traversal.location_pose(capsules, "forearm", 0.0), capsules)
    index = traversal.COLLECTION_LOCATIONS["forearm"][0]
    y = site.lift(np.random.default_rng(0).uniform(constants.TARGET_LOW, constants.TARGET_HIGH, (samples, 4)))
    poses = site.sensor_pose(y)
    start = time.perf_counter()
    for pose in poses:
        human.sensor_label(pose, capsules[index : index + 1])
    label = (time.perf_counter() - start) / samples
    arm = control.Controller(scene, control_period=CONTROL_PERIOD)  # as the collection builds it
    arm.set_target(poses[0])
    start = time.perf_counter()
    for _ in range(ik_steps):
        arm._control_tick()
    ik_step = (time.perf_counter() - start) / ik_steps
    sensor, in_sensor = Sensor(cover=cover), site.in_sensor_frame(poses)
    sensor.capacitance(in_sensor[: collection.SENSOR_BATCH])  # loads the fast path
    start = time.perf_counter()
    for i in range(0, samples, collection.SENSOR_BATCH):
        sensor.capacitance(in_sensor[i : i + collection.SENSOR_BATCH])
    return {"label_s": label, "sensor_s": (time.perf_counter() - start) / samples, "ik_step_s": ik_step}


def physics_only(seconds: float = 20.0, repeats: int = 3) -> dict:
    """Wall seconds per simulated second of MuJoCo alone on the collection's scene (best of `repeats`)."""
    walls = []
    for _ in range(repeats):
        scene = scenes.build_scene("training", "collection_arm", cover="none")
        steps = round(seconds / scene.model.opt.timestep)
        start = time.perf_counter()
        scene.step(steps)
        walls.append(time.perf_counter() - start)
    return {"simulated_s": seconds, "wall_s": min(walls), "wall_s_per_simulated_s": min(walls) / seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=40, help="iterations per location (default 40)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--cover", default="gown", help="gown or wet_cloth (default gown)")
    ns = parser.parse_args()
    logging.getLogger("capsim.world.control").setLevel(logging.ERROR)  # safety stops are counted, not logged
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as folder:
        args = recording.Args(out=Path(folder) / "data", iterations=ns.iterations, workers=ns.workers, cover=ns.cover)
        summary = recording.collect(args, progress=False)
    load_after = os.getloadavg()
    stages = per_sample_costs(ns.cover)
    physics = physics_only()

    wall, robot, windows = summary["wall_time_s"], summary["robot_time_s"], summary["windows"]
    # The IK alone (10 steps per robot second) beside the physics of that second: the floor under the loop's ratio.
    ik_floor = 1.0 + stages["ik_step_s"] / CONTROL_PERIOD / physics["wall_s_per_simulated_s"]
    samples = sum(s["samples"] for s in summary["locations"].values())
    full_robot = robot * FULL_ITERATIONS / ns.iterations
    full_windows = (samples * FULL_ITERATIONS / ns.iterations) - len(collection.LOCATIONS) * (constants.WINDOW - 1)
    full_wall = wall * full_robot / robot
    result = {
        "machine": machine(),
        "load_average_1min": {"before": load_before[0], "after": load_after[0]},
        "run": {"locations": list(args.locations), "iterations": ns.iterations, "workers": ns.workers,
                "cover": ns.cover},
        "measured": {
            "wall_s": wall,
            "robot_time_s": robot,
            "samples": samples,
            "windows": windows,
            "windows_per_s": windows / wall,
            "samples_per_s": samples / wall,
            "robot_s_per_wall_s": robot / wall,
        },
        "full_run_extrapolated": {
            "iterations_per_location": FULL_ITERATIONS,
            "robot_time_min": full_robot / 60,
            "windows": full_windows,
            "wall_min": full_wall / 60,
            "wall_min_for_paper_630k_windows": PAPER_WINDOWS / (samples / wall) / 60,
            "target_min": TARGET_MINUTES,
            "meets_target": full_wall / 60 <= TARGET_MINUTES,
            "speedup_over_paper_105_min_robot_time": PAPER_ROBOT_MINUTES / (full_wall / 60),
        },
        "per_sample_single_process_s": stages,
        "physics_only": physics,
        "ratio_to_physics_per_worker": (wall * ns.workers / robot) / physics["wall_s_per_simulated_s"],
        "ik_alone_ratio_to_physics": ik_floor,
        "locations": summary["locations"],
    }
    fileio.atomic_write_json(OUT, result)

    m, f = result["measured"], result["full_run_extrapolated"]
    print(f"# Collection benchmark ({machine()}; 1-min load {load_before[0]:.1f} -> {load_after[0]:.1f})\n")
    print(f"reduced run: 6 locations x {ns.iterations} iterations, {ns.workers} workers, cover {ns.cover}")
    print(f"  {m['windows']} windows, {m['samples']} samples, {robot:.0f} s of robot time in {wall:.1f} s")
    print(f"  {m['windows_per_s']:.0f} windows/s, {m['samples_per_s']:.0f} samples/s, "
          f"{m['robot_s_per_wall_s']:.1f} robot s per wall s")
    print(f"full run (6 x {FULL_ITERATIONS}): {f['windows']:.0f} windows, {f['robot_time_min']:.0f} min of robot "
          f"time -> {f['wall_min']:.1f} min wall (target {TARGET_MINUTES:.0f}: "
          f"{'met' if f['meets_target'] else 'not met'}); 630,000 windows at this rate: "
          f"{f['wall_min_for_paper_630k_windows']:.1f} min")
    print(f"  {f['speedup_over_paper_105_min_robot_time']:.1f} x faster than the paper's 105 min of robot time")
    print(f"per sample, one process: label {stages['label_s'] * 1e6:.0f} us, "
          f"sensor {stages['sensor_s'] * 1e6:.0f} us; one IK step {stages['ik_step_s'] * 1e3:.2f} ms (10 a robot second)")
    print(f"loop against physics alone: {result['ratio_to_physics_per_worker']:.1f} x the wall time per robot second "
          f"per worker (physics alone {1 / physics['wall_s_per_simulated_s']:.0f} x real time; target <= 2); "
          f"physics and the IK alone: {ik_floor:.1f} x\n")
    print("| location | tracking mean / p95 / max (mm) | rotation mean (mrad) | samples < 4 mm | min clearance (mm) "
          "| force stops | targets lifted |")
    print("|---|---|---|---|---|---|---|")
    for name, s in result["locations"].items():
        t = s["tracking"]["position_error_m"]
        print(f"| {name} | {t['mean'] * 1e3:.1f} / {t['p95'] * 1e3:.1f} / {t['max'] * 1e3:.1f} | "
              f"{s['tracking']['rotation_error_rad']['mean'] * 1e3:.0f} | {s['clearance']['samples_below_limit']} | "
              f"{s['clearance']['min_m'] * 1e3:.1f} | {s['force_stops']} | {s['lift']['targets_lifted']} |")


if __name__ == "__main__":
    main()
