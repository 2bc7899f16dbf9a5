"""How the Teensy's slow baseline drift limits closed-loop dressing.

The limb adds only ~2 counts per electrode at the dressing height of 5 cm, and less to the
differences between electrodes that carry p_y and the angles, so a per-pin drift of a count or
two (constant over a 0.5 s window) hides part of the pose. This runs one model on the
dressing-static trials of the four participants with the readout's drift set to each value of
--drift (everything else as `python -m capsim.evaluate`) and reports successes and the
estimation error.

    python experiments/drift_ablation.py [--model assets/estimator_gown.pt] [--drift 0 0.5 2]
        [--trials 2] [--out experiments/results/drift_ablation]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as `python -m capsim.evaluate` runs

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from tqdm import tqdm

from capsim import evaluate, fileio, human
from capsim.estimator import load_estimator
from capsim.follow import Model
from capsim.readout import ReadoutConfig
from capsim.sensor import Sensor

SCENARIO = "dressing-static"
PARTICIPANTS = tuple(name for name in human.PERSON_NAMES if name.startswith("participant"))
KEYS = ("mae_p_y_cm", "mae_p_z_cm", "mae_theta_y_deg", "mae_theta_z_deg")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=evaluate.PROJECT_ROOT / evaluate.DEFAULT_MODELS["gown"])
    parser.add_argument("--drift", type=float, nargs="+", default=[0.0, ReadoutConfig().drift_std_counts, 2.0])
    parser.add_argument("--trials", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/drift_ablation"))
    args = parser.parse_args()
    estimator = Model(load_estimator(args.model))
    scenario = evaluate.SCENARIOS[SCENARIO]
    sensor = Sensor(cover=scenario.cover)
    rows = []
    jobs = [(d, p, t) for d in args.drift for p in PARTICIPANTS for t in range(args.trials)]
    results = {d: [] for d in args.drift}
    for drift, participant, trial in tqdm(jobs, desc="trials"):
        readout = dataclasses.replace(ReadoutConfig(), drift_std_counts=drift)
        metrics = evaluate.run_trial(scenario, participant, trial, estimator, sensor=sensor, readout=readout)["metrics"]
        results[drift].append(metrics)
    for drift, trials in results.items():
        rows.append({
            "drift_std_counts": drift, "trials": len(trials), "successes": sum(m["success"] for m in trials),
            "stops": {s: sum(m["stop"] == s for m in trials) for s in sorted({m["stop"] for m in trials})},
            **{k: float(np.mean([m[k] for m in trials])) for k in KEYS},
        })
    report = {"model": args.model.name, "scenario": SCENARIO, "participants": list(PARTICIPANTS),
              "trials_per_participant": args.trials, "default_drift_std_counts": ReadoutConfig().drift_std_counts,
              "rows": rows}
    lines = [f"# Readout drift and closed-loop dressing ({SCENARIO}, model `{args.model.name}`)", "",
             "| drift std (counts) | success | stops | MAE p_y cm | MAE p_z cm | MAE theta_y deg | MAE theta_z deg |",
             "|---:|---|---|---:|---:|---:|---:|"]
    for row in rows:
        stops = ", ".join(f"{k} {v}" for k, v in row["stops"].items())
        lines.append(f"| {row['drift_std_counts']:g} | {row['successes']}/{row['trials']} | {stops} | "
                     + " | ".join(f"{row[k]:.2f}" for k in KEYS) + " |")
    text = "\n".join(lines) + "\n"
    fileio.atomic_write_json(args.out.with_suffix(".json"), report)
    fileio.atomic_write_text(args.out.with_suffix(".md"), text)
    print(text)


if __name__ == "__main__":
    main()
