"""How fast a person may jerk the limb into the tool before the force stop is overshot (issue 13).

The same jerk as the fault table's (size 6 cm, toward the sensor, 5 s into the traverse) takes
0.1-0.8 s, so its peak limb speed (1.875 size / duration, `capsim.loop.faults.Jerk`) runs from
1.1 m/s down to 0.14 m/s, in every scenario, with the shipped estimator of the scenario's cover.
By default on participant 1, trial 0, seed 0; with --worst TABLE, on each scenario's trial with the
highest peak force under the default jerk in that fault table (`fault_table.py`'s JSON): the limb
nearest the tool, so it meets the tool at the jerk's peak speed with most of the jerk to come.
Each cell reports the largest 100 Hz F/T sample and the peak over every 2 ms physics step against
the threshold + 1 N, and the limb's speed into the tool when it met it (`fault_table.contact`).

    python experiments/jerk_envelope.py [--out experiments/results] [--workers 1] [--worst TABLE]
        [--stem jerk_envelope] [--gown-model assets/estimator_gown.pt]
        [--wet-cloth-model assets/estimator_wet_cloth.pt] [--arm-gains soft-pd]

writes OUT/STEM.{json,md,png} (about 4 minutes on one core: most trials end at the force stop).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from fault_table import command_line, contact, parse, run_cells  # noqa: E402
from sweep_reports import write_report  # noqa: E402

from capsim.loop.faults import Fault  # noqa: E402
from capsim.loop.trial import SCENARIOS  # noqa: E402

SIZE = 0.06
DURATIONS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.6, 0.8)
FIRST_TRIAL = {"participant": "participant1", "trial": 0, "seed": 0}


def peak_speed(duration: float) -> float:
    """Peak limb speed (m/s) of the quintic jerk of SIZE over `duration`."""
    return 1.875 * SIZE / duration


def worst_trials(table: Path) -> dict[str, dict]:
    """Per scenario, the participant, trial and seed of the default jerk's trial with the highest peak force in
    `table` (a fault table's JSON: each cell's `worst`)."""
    default = Fault("jerk").describe()
    worst: dict[str, dict] = {}
    for cell in json.loads(Path(table).read_text())["cells"]:
        best = worst.get(cell["scenario"])
        if cell["fault"] == default and (best is None or cell["worst"]["peak_force_n"] > best["peak_force_n"]):
            worst[cell["scenario"]] = {**cell["worst"], "seed": cell["seed"]}
    return {name: {k: w[k] for k in FIRST_TRIAL} for name, w in worst.items()}


def report(cells: list[dict], arm_gains: str, source: str) -> list[str]:
    lines = [
        "# Jerk envelope",
        "",
        f"The limb jerked {100 * SIZE:.0f} cm toward the sensor 5 s into the traverse, over 0.1-0.8 s; the shipped "
        f"model of each scenario's cover; the arm's joint gains `{arm_gains}`; {source}. The limb's speed into the "
        "tool at contact: the jerk's (quintic profile) when the 100 Hz force first rose 1 N over its value at the "
        "onset, plus the scripted motion's, along the jerk's direction. `python experiments/jerk_envelope.py` "
        "writes this file, its JSON and its PNG.",
        "",
        "| scenario | participant | trial | seed | duration s | peak limb speed m/s | limb at contact m/s "
        "| still to come cm | stop | max force N (100 Hz) | peak force N (500 Hz) | limit N |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        over = "" if c["within_limit"] else " **over**"
        met = c.get("jerk", {}).get("contact") or {}
        speed = "-" if not met else f"{met['contact_speed_m_s']:.2f}"
        left = "-" if not met else f"{100 * met['remaining_m']:.1f}"
        lines.append(f"| {c['scenario']} | {c['participant']} | {c['trial']} | {c['seed']} | {c['duration_s']:g} "
                     f"| {c['peak_speed_m_s']:.2f} | {speed} | {left} | {c['stop']} | {c['max_force_n']:.2f} "
                     f"| {c['peak_force_n']:.2f}{over} | {c['limit_n']:g} |")
    return lines


def figure(cells: list[dict]):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in dict.fromkeys(c["scenario"] for c in cells):
        mine = [c for c in cells if c["scenario"] == name]
        ax.plot([c["peak_speed_m_s"] for c in mine], [c["peak_force_n"] for c in mine], "o-", label=name)
    for limit in sorted({c["limit_n"] for c in cells}):
        ax.axhline(limit, color="grey", lw=0.8, ls="--")
        ax.annotate(f"{limit:g} N", (ax.get_xlim()[0], limit), textcoords="offset points", xytext=(2, 2), fontsize=8)
    ax.set_yscale("log")
    ax.set_xlabel("peak limb speed of the jerk (m/s)")
    ax.set_ylabel("peak force, every physics step (N)")
    ax.set_title(f"{100 * SIZE:.0f} cm jerk into the tool; dashed: threshold + 1 N (dressing, bathing)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def main() -> None:
    parser = command_line(__doc__.splitlines()[0])
    parser.add_argument("--worst", type=Path, metavar="TABLE",
                        help="a fault table's JSON: sweep each scenario's trial with the highest peak force under the "
                             "default jerk (default: participant 1, trial 0, seed 0)")
    parser.add_argument("--stem", default="jerk_envelope", help="the output files' name, without suffix")
    args, models = parse(parser)
    if args.worst is None:
        trials, source = dict.fromkeys(SCENARIOS, FIRST_TRIAL), "participant 1, trial 0, seed 0"
    else:
        try:
            trials = worst_trials(args.worst)
        except (OSError, ValueError, KeyError, TypeError) as error:
            parser.error(f"cannot read the fault table {args.worst}: {error}")
        if set(trials) != set(SCENARIOS):
            parser.error(f"the fault table {args.worst} lacks the default jerk in {sorted(set(SCENARIOS) - set(trials))}")
        source = f"each scenario's trial with the highest peak force under the default jerk in `{args.worst.name}`"
    grid = [(name, duration) for name in SCENARIOS for duration in DURATIONS]
    jobs = [dict(scenario=name, estimator="model", model=str(models[SCENARIOS[name].task.cover]), **trials[name],
                 fault=Fault("jerk", duration=duration, size=SIZE).describe()) for name, duration in grid]
    cells = run_cells(jobs, args.workers, "jerk envelope", args.arm_gains)
    for cell, (_, duration) in zip(cells, grid):
        cell.update(duration_s=duration, peak_speed_m_s=peak_speed(duration))
        if "jerk" in cell:  # the trial reached the onset
            cell["jerk"]["contact"] = contact(cell)
            cell["jerk"].pop("force_trace")
        cell.pop("events")
    write_report(args.out, args.stem, figure(cells), {"size_m": SIZE, "arm_gains": args.arm_gains,
                                                      "trials": trials, "cells": cells},
                 report(cells, args.arm_gains, source))


if __name__ == "__main__":
    main()
