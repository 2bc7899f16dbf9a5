"""Simulated seconds per wall-clock second of a dressing run, with and without recording.

The run: the training subject in the dressing pose with vertical arm motion; the controller's
target slides along the moving arm's traversal (hand to shoulder, 5 cm above the arm, taken
from the true limb pose) at 2 cm/s; inverse
kinematics at 10 Hz, physics at 500 Hz, and at 100 Hz the sensor reads the limb (capsim.sensing.sensor's
fast path, when it is available) and the label is computed. With recording, every 100 Hz sample
also goes to a rerun file through capsim.loop.record.Recorder.

    python experiments/bench_scene.py [--duration 10] [--out experiments/results/bench_scene.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from capsim.world import human, robot, scene, traversal
from capsim.world.control import Controller, ForceMonitor

SAMPLE_PERIOD = 0.01  # s, 100 Hz sensor
TRAVEL_SPEED = 0.02  # m/s along the limb
HEIGHT = 0.05  # m above the arm


def _sensor() -> tuple[Callable[[np.ndarray], np.ndarray] | None, str]:
    """The fast sensor model, or None and the reason it cannot be used."""
    try:
        from capsim.sensing.sensor import Sensor

        sensor = Sensor()
        sensor.capacitance(np.zeros((0, 7)), method="fast")
    except Exception as error:  # any failure means "no sensor", reported in the results
        return None, f"{type(error).__name__}: {error}"
    return (lambda capsules: sensor.capacitance(capsules, method="fast")), "capsim.sensing.sensor.Sensor fast path"


def run(duration: float, record_dir: Path | None, sensor: Callable[[np.ndarray], np.ndarray] | None) -> dict:
    built = scene.build_scene("training", "dressing", motion=human.Motion("vertical", seed=0))
    controller = Controller(built, monitor=ForceMonitor(10.0))
    recorder = None
    if record_dir is not None:
        from capsim.loop.record import Recorder

        recorder = Recorder(record_dir / "bench.rrd", built.model, sensor_site=robot.SENSOR_SITE)
    samples = round(duration / SAMPLE_PERIOD)
    start = time.perf_counter()
    for k in range(samples):
        if k % 10 == 0:
            capsules = built.limb_capsules_world()
            controller.set_target(traversal.traversal_pose(capsules, built.limb, TRAVEL_SPEED * built.time, HEIGHT))
        controller.step(SAMPLE_PERIOD)
        readings = None if sensor is None else sensor(built.capsules_in_sensor_frame())
        label = built.label()
        if recorder is not None:
            recorder.log(
                built.time,
                built.data,
                readings=readings,
                labels=label,
                force=built.ft_force(),
                capsules=built.limb_capsules_world(),
            )
    if recorder is not None:
        recorder.close()
    wall = time.perf_counter() - start
    return {
        "simulated_s": built.time,
        "wall_s": wall,
        "sim_s_per_wall_s": built.time / wall,
        "halted": controller.halted,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "bench_scene.json")
    args = parser.parse_args()
    if not (np.isfinite(args.duration) and args.duration > 0):
        parser.error("--duration must be a positive number of seconds")

    sensor, sensor_source = _sensor()
    results = {
        "scene": "training / dressing / vertical motion, 2 cm/s along the arm",
        "rates_hz": {"ik": 10, "physics": round(1.0 / scene.TIMESTEP), "sensor": round(1.0 / SAMPLE_PERIOD)},
        "sensor": sensor_source if sensor is not None else f"not used ({sensor_source})",
        "machine": {"processor": platform.processor() or platform.machine(), "python": platform.python_version()},
        "runs": {},
    }
    results["runs"]["without_recording"] = run(args.duration, None, sensor)
    with tempfile.TemporaryDirectory() as folder:
        results["runs"]["with_recording"] = run(args.duration, Path(folder), sensor)
    for name, result in results["runs"].items():
        print(f"{name:>18}: {result['sim_s_per_wall_s']:.2f} simulated s per wall s")
    print(f"sensor: {results['sensor']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
