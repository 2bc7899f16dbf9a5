"""Speed of the closed-loop trials: a trial's wall time against MuJoCo stepping the same scene for
the same simulated time (the ratio issue 15 asks to bring to <= 2), the real-time factor with and
without recording, where a trial's time goes, and the wall time of the paper's whole table.

A trial is `capsim.loop.trial.run_trial` for participant1, trial 0. The estimator is an untrained
network of the paper's size (300 -> 4 x 400 -> 4) evaluated on every window, so that its cost is
counted, while the trial follows the scene's true label (an untrained network's output would end
the trial early). The bathing scenarios use the wet-cloth sensor model if its fitted fast path
exists and the gown model in its place otherwise (the same cost; recorded in the JSON).
Physics only: the same scene built the same way (the washcloth laid on the skin for bathing), the
arm holding its start, `Scene.step` for as many physics steps as the trial took (a still limb in
one MuJoCo call, a moving one placed every step): no sensing, estimation, IK or force monitor.
The trial's physics replayed: MuJoCo alone stepping the trial's own scene from the state its first
step started at, each step's actuator commands as the trial set them (the arm moving and pressing
as it did, the cloth's contacts included), no sensing, estimation, IK or monitor; it must end in the
trial's final state bit for bit (checked). For bathing this physics costs about twice the still
arm's, so it is the fairer floor; both ratios are reported.
Arm control alone: the same scene and steps with the paper's control structure and nothing else, the
`capsim.world.control.Controller` as the follower builds it (mink IK at 10 Hz, the 500 Hz force monitor and
compliant yield) driving the sensor along the limb's traversal at y_desired's height and the loop's
2 cm/s, the limb where it is now: no sensing or estimation. Its ratio to physics alone is the floor
under any trial's; its mean IK step is printed beside the physics of one control period.
The breakdown is one cProfile run of dressing-static, cumulative seconds of the loop's parts.
Like the command, it runs with one BLAS and one torch thread (OPENBLAS_NUM_THREADS, unless set):
on a 2-core machine OpenBLAS threads made a trial about 3x slower. The machine is shared, so
every timing is the fastest of --repeats runs (all are kept), and the process's CPU time is
reported beside the wall time. The table's wall time is the fastest trial of each scenario times
8, in one process. Writes the JSON and, beside it, the table as Markdown.

    python experiments/bench_evaluate.py [--repeats 3] [--out experiments/results/bench_evaluate.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as `python -m capsim.evaluate` runs; set before numpy loads

import argparse
import cProfile
import platform
import pstats
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from capsim import errors, fileio
from capsim.constants import CONTROL_PERIOD, WINDOW
from capsim.learning.network import (
    Estimator,
    HeightBaseline,
    Normalisation,
    make_network,
)
from capsim.loop import trial
from capsim.loop.follow import ADVANCE_SPEED
from capsim.loop.task import World
from capsim.loop.trial import trial_seed
from capsim.sensing.sensor import Sensor
from capsim.world import control, human, traversal
from capsim.world import scene as scenes

TARGET_RATIO = 2.0
"""Issue 15: a trial's wall time at most twice that of its physics alone."""
BREAKDOWN = {
    "physics (mj_step)": "<built-in method mujoco._functions.mj_step>",
    "IK (mink, 10 Hz)": "control.py:_control_tick",
    "force monitor": "control.py:check",
    "F/T reading": "scene.py:ft_force",
    "sensor model (fast path)": "sensor.py:capacitance",
    "sensor-fault monitor": "monitor.py:frames",
    "estimator (network)": "estimator.py:predict",
    "true label": "scene.py:label",
    "sleeve rule": "trial.py:update",
}
"""Parts of a trial's time: label -> the profiled function (file:function)."""


class NetworkCost:
    """Runs an untrained network of the paper's size on each window (its cost) and returns the truth."""

    name = "network-cost"
    normalisation = None

    def __init__(self) -> None:
        torch.manual_seed(0)
        normalisation = Normalisation(np.zeros(6), np.ones(6), np.zeros(4), np.ones(4))
        self.network = Estimator(make_network(WINDOW, 6), normalisation, {}, HeightBaseline(1.0, 1.0, 0.0, (0.0, 0.15)))

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray:
        self.network.predict(window)
        return np.array(truth, dtype=float)


def _sensor(cover: str) -> tuple[Sensor, str]:
    sensor = Sensor(cover=cover)
    try:
        trial.check_sensor(sensor)
        return sensor, cover
    except errors.ConfigurationError:
        return Sensor(cover="gown"), f"gown (stand-in: no {cover} fast path)"


def _trial(name: str, repeats: int, record: Path | None = None) -> dict:
    scenario = trial.SCENARIOS[name]
    sensor, used = _sensor(scenario.task.cover)
    walls, cpus = [], []
    for _ in range(repeats):
        started, cpu = time.perf_counter(), time.process_time()
        metrics = trial.run_trial(scenario, "participant1", 0, NetworkCost(), sensor=sensor, record=record)["metrics"]
        walls.append(time.perf_counter() - started)
        cpus.append(time.process_time() - cpu)
    simulated = metrics["duration_s"] + 0.5  # the traverse and the first window
    return {"scenario": name, "sensor": used, "simulated_s": simulated, "wall_s": min(walls), "wall_s_all": walls,
            "cpu_s": min(cpus), "real_time_factor": simulated / min(walls),
            "real_time_factor_per_cpu_s": simulated / min(cpus), "stop": metrics["stop"],
            "recording_mb": record.stat().st_size / 1e6 if record is not None else None}


def _bench_scene(name: str) -> scenes.Scene:
    """The scenario's scene for participant1, trial 0, built as the trial builds it (the washcloth
    configured for bathing), at its start."""
    scenario = trial.SCENARIOS[name]
    motion = None if scenario.motion == "static" else human.Motion(
        scenario.motion, seed=trial_seed(0, name, "participant1", 0))
    scene = scenes.build_scene("participant1", scenario.posture, motion=motion, start_height=scenario.task.start_height)
    scenario.task.prepare_scene(scene, World())
    return scene


def _physics_only(name: str, steps: int, repeats: int) -> dict:
    """Wall time of MuJoCo alone stepping the scenario's scene `steps` times (module docstring)."""
    walls = []
    for _ in range(repeats):
        scene = _bench_scene(name)
        started = time.perf_counter()
        scene.step(steps)
        walls.append(time.perf_counter() - started)
    return {"steps": steps, "wall_s": min(walls), "wall_s_all": walls}


def _replayed(name: str, repeats: int) -> dict:
    """Wall time of MuJoCo alone replaying one trial's physics: the trial's scene from the state
    its first physics step started at, each step's actuator commands as the trial set them
    (module docstring). The replay must end in the trial's final state bit for bit."""
    scenario = trial.SCENARIOS[name]
    sensor, _ = _sensor(scenario.task.cover)
    built, commands = [], []
    build_scene, step = scenes.build_scene, scenes.Scene.step

    def build_and_keep(*args, **kwargs):
        built.append(build_scene(*args, **kwargs))
        return built[-1]

    def step_and_record(scene, n=1):
        if not commands:
            commands.append(_state(scene))
        commands.extend([scene.data.ctrl.copy()] * n)
        step(scene, n)

    scenes.build_scene, scenes.Scene.step = build_and_keep, step_and_record
    try:
        trial.run_trial(scenario, "participant1", 0, NetworkCost(), sensor=sensor)
    finally:
        scenes.build_scene, scenes.Scene.step = build_scene, step
    scene, final = built[0], _state(built[0])
    start, commands = commands[0], commands[1:]
    walls = []
    for _ in range(repeats):
        mujoco.mj_setState(scene.model, scene.data, start, STATE)
        ctrl = scene.data.ctrl
        started = time.perf_counter()
        for command in commands:
            ctrl[:] = command
            scene.step()
        walls.append(time.perf_counter() - started)
    return {"steps": len(commands), "wall_s": min(walls), "wall_s_all": walls,
            "identical_to_trial": bool(np.array_equal(_state(scene), final))}


STATE = mujoco.mjtState.mjSTATE_INTEGRATION | mujoco.mjtState.mjSTATE_WARMSTART
"""What a replay restores: the physics state, time, controls, mocap bodies and the solver's warm start."""


def _state(scene: scenes.Scene) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(scene.model, STATE))
    mujoco.mj_getState(scene.model, scene.data, state, STATE)
    return state


def _arm_only(name: str, steps: int, repeats: int) -> dict:
    """Wall time of the scene stepped `steps` times under the arm's controller alone (module docstring)."""
    scenario = trial.SCENARIOS[name]
    walls = []
    periods = round(steps * scenes.TIMESTEP / CONTROL_PERIOD)
    for _ in range(repeats):
        scene = _bench_scene(name)
        arm = _TimedController(scene, monitor=control.ForceMonitor(scenario.task.force_threshold),
                               control_period=CONTROL_PERIOD, retreat=True)
        height = float(scenario.task.desired[1])
        started = time.perf_counter()
        for period in range(periods):
            distance = ADVANCE_SPEED * CONTROL_PERIOD * (period + 1)
            arm.set_target(traversal.traversal_pose(scene.limb_capsules_world(), scene.limb, distance, height))
            arm.step()
        walls.append(time.perf_counter() - started)
    return {"periods": periods, "wall_s": min(walls), "wall_s_all": walls, "halted": arm.halted,
            "ik_tick_ms": 1e3 * arm.tick_s / arm.ticks}


class _TimedController(control.Controller):
    """The Controller, timing its control ticks (the mink IK step)."""

    tick_s, ticks = 0.0, 0

    def _control_tick(self) -> None:
        started = time.perf_counter()
        super()._control_tick()
        self.tick_s += time.perf_counter() - started
        self.ticks += 1


def _breakdown() -> dict:
    """Cumulative seconds of each part of one dressing-static trial (BREAKDOWN), and the total."""
    scenario = trial.SCENARIOS["dressing-static"]
    sensor, _ = _sensor(scenario.task.cover)
    profile = cProfile.Profile()
    profile.enable()
    trial.run_trial(scenario, "participant1", 0, NetworkCost(), sensor=sensor)
    profile.disable()
    stats = pstats.Stats(profile).stats
    seconds = {}
    for (file, _, function), (_, _, _, cumulative, _) in stats.items():
        key = function if file == "~" else f"{Path(file).name}:{function}"
        seconds[key] = seconds.get(key, 0.0) + cumulative
    total = max(cumulative for (_, _, _, cumulative, _) in stats.values())
    parts = {label: seconds.get(key, 0.0) for label, key in BREAKDOWN.items()}
    return {"total_s": total, "parts_s": parts, "note": "cProfile (which slows Python down): read the shares"}


def markdown(results: dict) -> str:
    """The per-scenario table of a results dict, with the machine it was measured on."""
    m = results["machine"]
    lines = [
        "# Trial loop against physics alone\n",
        f"Machine: {m['processor']}, {m['cpus']} cores ({m['platform']}); one BLAS and one torch thread; "
        f"1-min load {m['load_average_1min']['before']:.1f} -> {m['load_average_1min']['after']:.1f}. "
        f"Best of the runs; target ratio <= {results['target_ratio_to_physics']:g}.\n",
        "| scenario | trial wall s | physics alone s (ratio) | trial's physics replayed s (ratio) "
        "| arm control alone s (ratio to physics alone) | one IK step / physics of a control period (ms) "
        "| trial x real time |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in results["per_scenario"]:
        lines.append(
            f"| {t['scenario']} | {t['wall_s']:.2f} | {t['physics_only_wall_s']:.2f} ({t['ratio_to_physics']:.2f}) "
            f"| {t['replay_wall_s']:.2f} ({t['ratio_to_replay']:.2f}) | {t['arm_only_wall_s']:.2f} "
            f"({t['arm_only_ratio_to_physics']:.1f}) | {t['ik_tick_ms']:.2f} / {t['physics_ms_per_control_period']:.2f} "
            f"| {t['real_time_factor']:.1f} |")
    recorded = results["trial"]["with_recording"]["real_time_factor"]
    lines.append(f"\nWith recording, dressing-static runs at {recorded:.1f} x real time; the paper's table "
                 f"(40 trials) takes about {results['table']['wall_s_extrapolated'] / 60:.1f} min in one process.\n")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs per timing; the fastest counts")
    parser.add_argument("--out", type=Path, default=Path("experiments/results/bench_evaluate.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # as `python -m capsim.evaluate` runs
    load_before = os.getloadavg()[0]
    plain = _trial("dressing-static", args.repeats)
    with tempfile.TemporaryDirectory() as folder:
        recorded = _trial("dressing-static", args.repeats, Path(folder) / "trial.rrd")
    per_scenario = [plain] + [_trial(name, args.repeats) for name in list(trial.SCENARIOS)[1:]]
    timestep = scenes.TIMESTEP
    for row in per_scenario:
        physics = _physics_only(row["scenario"], round(row["simulated_s"] / timestep), args.repeats)
        row.update(physics_only_wall_s=physics["wall_s"], physics_only_wall_s_all=physics["wall_s_all"],
                   physics_steps=physics["steps"], physics_real_time_factor=row["simulated_s"] / physics["wall_s"],
                   ratio_to_physics=row["wall_s"] / physics["wall_s"])
        replay = _replayed(row["scenario"], args.repeats)
        if not replay["identical_to_trial"]:
            raise SystemExit(f"{row['scenario']}: the replay did not end in the trial's state")
        row.update(replay_wall_s=replay["wall_s"], replay_wall_s_all=replay["wall_s_all"], replay_steps=replay["steps"],
                   replay_identical_to_trial=True, ratio_to_replay=row["wall_s"] / replay["wall_s"])
        arm = _arm_only(row["scenario"], physics["steps"], args.repeats)
        row.update(arm_only_wall_s=arm["wall_s"], arm_only_wall_s_all=arm["wall_s_all"], arm_only_halted=arm["halted"],
                   ik_tick_ms=arm["ik_tick_ms"], physics_ms_per_control_period=1e3 * physics["wall_s"] / arm["periods"],
                   arm_only_ratio_to_physics=arm["wall_s"] / physics["wall_s"])
    table_wall = 8 * sum(t["wall_s"] for t in per_scenario)
    results = {
        "trial": {"without_recording": plain, "with_recording": recorded},
        "target_ratio_to_physics": TARGET_RATIO,
        "meets_target": {t["scenario"]: t["ratio_to_physics"] <= TARGET_RATIO for t in per_scenario},
        "meets_target_against_replay": {t["scenario"]: t["ratio_to_replay"] <= TARGET_RATIO for t in per_scenario},
        "per_scenario": per_scenario,
        "breakdown_dressing_static": _breakdown(),
        "table": {"trials": 40, "wall_s_extrapolated": table_wall,
                  "how": "8 x the fastest trial of each scenario, one process"},
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
                    "torch_threads": torch.get_num_threads(),
                    "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS")},
    }
    fileio.atomic_write_json(args.out, results)
    fileio.atomic_write_text(args.out.with_suffix(".md"), markdown(results))
    for t in per_scenario:
        print(f"{t['scenario']}: trial {t['wall_s']:.2f} s, physics only {t['physics_only_wall_s']:.2f} s "
              f"({t['physics_steps']} steps): ratio {t['ratio_to_physics']:.1f} (target <= {TARGET_RATIO:g}); "
              f"the trial's physics replayed {t['replay_wall_s']:.2f} s (ratio {t['ratio_to_replay']:.1f}); "
              f"arm control alone {t['arm_only_wall_s']:.2f} s (ratio {t['arm_only_ratio_to_physics']:.1f}; one IK step "
              f"{t['ik_tick_ms']:.2f} ms against {t['physics_ms_per_control_period']:.2f} ms of physics a period); "
              f"{t['real_time_factor']:.1f}x real time (physics alone {t['physics_real_time_factor']:.0f}x)")
    print(f"recording: {recorded['real_time_factor']:.1f}x real time; whole table (40 trials) ~{table_wall / 60:.1f} min "
          "in one process")
    breakdown = results["breakdown_dressing_static"]
    print(f"where dressing-static's {breakdown['total_s']:.2f} s go (cProfile): " + ", ".join(
        f"{label} {seconds:.2f}" for label, seconds in breakdown["parts_s"].items()))


if __name__ == "__main__":
    main()
