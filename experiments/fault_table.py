"""Fault table (issue 13): every scenario under every fault, on the shipped models.

For each scenario (dressing-static, -vertical, -lateral, bathing-leg, -arm) and each fault of
`capsim.loop.faults` at its defaults (onset 5 s into the traverse; electrode 1; emi 5 bursts/s of
200 counts; drift-step +30 counts; jerk 6 cm in 0.2 s into the tool), one trial (participant 1,
trial 0) with the shipped estimator of the scenario's cover: success, the force (max of the
100 Hz F/T samples and peak over every 2 ms physics step, against the threshold + 1 N), whether
the sensor-fault monitor flagged the fault, its latency and what the robot did. Fault-free
trials of each scenario, with the model and with the ground truth, give the monitor's false
detections.

    python experiments/fault_table.py [--out experiments/results] [--workers 1]
        [--gown-model assets/estimator_gown.pt] [--wet-cloth-model assets/estimator_wet_cloth.pt]
        [--arm-gains soft-pd]

writes OUT/fault_table.json and OUT/fault_table.md (about 5 minutes on one core). Rerun the
same command after a model is replaced.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from tqdm import tqdm  # noqa: E402

from capsim import fileio, resources  # noqa: E402
from capsim.learning.network import load_estimator  # noqa: E402
from capsim.loop.faults import FAULT_NAMES, parse_fault  # noqa: E402
from capsim.loop.policy import GroundTruth, Model  # noqa: E402
from capsim.loop.trial import SCENARIOS, World, run_trial  # noqa: E402
from capsim.processes import die_with_parent, ordered_results  # noqa: E402
from capsim.sensing.sensor import Sensor  # noqa: E402
from capsim.world.robot import ARM_GAINS, DEFAULT_GAINS  # noqa: E402

PARTICIPANT, TRIAL, SEED = "participant1", 0, 0
KEYS = ("success", "stop", "max_force_n", "peak_force_n", "fault_detected", "detection_check", "detection_latency_s",
        "fault_action", "fault_at_s", "duration_s")


def _cell(job: dict) -> dict:
    import torch

    torch.set_num_threads(1)
    scenario = SCENARIOS[job["scenario"]]
    if job["estimator"] == "model":
        estimator = Model(load_estimator(job["model"], expect_sensor={"cover": scenario.cover}))
    else:
        estimator = GroundTruth()
    faults = [job["fault"]] if job["fault"] else []
    metrics = run_trial(scenario, PARTICIPANT, TRIAL, estimator, sensor=Sensor(cover=scenario.cover), seed=SEED,
                        faults=faults, world=World(arm_gains=job["arm_gains"]))["metrics"]
    limit = scenario.force_threshold + 1.0
    return {"scenario": job["scenario"], "fault": parse_fault(job["fault"]).describe() if job["fault"] else "none",
            "estimator": job["estimator"], "limit_n": limit,
            "within_limit": metrics["peak_force_n"] <= limit, **{k: metrics[k] for k in KEYS},
            "events": metrics["events"]}


def _init() -> None:
    die_with_parent()


def _number(value, digits=2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def report(cells: list[dict], models: dict, arm_gains: str) -> str:
    faulty = [c for c in cells if c["fault"] != "none"]
    clean = [c for c in cells if c["fault"] == "none"]
    sensor = [c for c in faulty if not c["fault"].startswith("jerk")]
    lines = [
        "# Fault table",
        "",
        f"One trial per cell ({PARTICIPANT}, trial {TRIAL}, seed {SEED}), the shipped models: "
        + ", ".join(f"{cover} `{path}`" for cover, path in models.items())
        + f"; the arm's joint gains `{arm_gains}` (`capsim.world.robot.ARM_GAINS`)"
        + ". Faults at their defaults (`capsim.loop.faults`), 5 s into the traverse. Force: the largest of the 100 Hz "
        "F/T samples and the peak over every 2 ms physics step, against the force threshold + 1 N (11 N "
        "dressing, 21 N bathing). `python experiments/fault_table.py` writes this file and fault_table.json.",
        "",
        f"- Sensor faults detected: {sum(c['fault_detected'] for c in sensor)} / {len(sensor)}; latency "
        f"{_number(min((c['detection_latency_s'] for c in sensor if c['fault_detected']), default=None))}-"
        f"{_number(max((c['detection_latency_s'] for c in sensor if c['fault_detected']), default=None))} s.",
        f"- Peak force within the threshold + 1 N: {sum(c['within_limit'] for c in faulty)} / {len(faulty)} faulty "
        f"trials; {sum(c['within_limit'] for c in clean)} / {len(clean)} fault-free.",
        f"- False detections in fault-free trials: {sum(c['fault_detected'] for c in clean)} / {len(clean)} "
        "(model and ground truth, every scenario).",
        "",
        "| scenario | fault | estimator | success | stop | max force N (100 Hz) | peak force N (500 Hz) | limit N "
        "| detected | check | latency s | what the robot did |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        lines.append(
            f"| {c['scenario']} | {c['fault']} | {c['estimator']} | {'yes' if c['success'] else 'no'} | {c['stop']} "
            f"| {_number(c['max_force_n'])} | {_number(c['peak_force_n'])}{'' if c['within_limit'] else ' **over**'} "
            f"| {c['limit_n']:g} | {'yes' if c['fault_detected'] else 'no'} | {c['detection_check'] or '-'} "
            f"| {_number(c['detection_latency_s'])} | {c['fault_action']} |")
    lines += ["", "A jerk is a motion of the person, not a sensor fault: the monitor is not expected to flag it; "
              "the rate-aware force stop and the compliant retreat answer it.", ""]
    return "\n".join(lines)


def arguments(description: str) -> tuple[argparse.Namespace, dict[str, Path]]:
    """The command line of the fault experiments (--out, --workers, the model of each cover and the
    arm's gain set), and the models by cover."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--gown-model", type=Path, default=resources.model_file("gown"))
    parser.add_argument("--wet-cloth-model", type=Path, default=resources.model_file("wet_cloth"))
    parser.add_argument("--arm-gains", choices=list(ARM_GAINS), default=DEFAULT_GAINS)
    args = parser.parse_args()
    return args, {"gown": args.gown_model, "wet_cloth": args.wet_cloth_model}


def run_cells(jobs: list[dict], workers: int, desc: str, arm_gains: str) -> list[dict]:
    """`_cell` of every job with the arm's gain set `arm_gains`, in their order, on `workers`
    processes, with a progress bar."""
    with ProcessPoolExecutor(max(workers, 1), initializer=_init) as pool:
        futures = [pool.submit(_cell, {**job, "arm_gains": arm_gains}) for job in jobs]
        return list(tqdm(ordered_results(futures), total=len(jobs), unit="trial", desc=desc))


def main() -> None:
    args, models = arguments(__doc__.splitlines()[0])
    jobs = []
    for name, scenario in SCENARIOS.items():
        model = str(models[scenario.cover])
        jobs.append(dict(scenario=name, fault="", estimator="ground-truth", model=model))
        jobs.append(dict(scenario=name, fault="", estimator="model", model=model))
        jobs += [dict(scenario=name, fault=fault, estimator="model", model=model) for fault in FAULT_NAMES]
    cells = run_cells(jobs, args.workers, "fault table", args.arm_gains)
    shown = {cover: os.path.relpath(path, Path(__file__).resolve().parent.parent) for cover, path in models.items()}
    fileio.atomic_write_json(args.out / "fault_table.json", {"models": shown, "arm_gains": args.arm_gains,
                                                             "participant": PARTICIPANT, "trial": TRIAL, "seed": SEED,
                                                             "cells": cells})
    text = report(cells, shown, args.arm_gains)
    fileio.atomic_write_text(args.out / "fault_table.md", text)
    print(text)


if __name__ == "__main__":
    main()
