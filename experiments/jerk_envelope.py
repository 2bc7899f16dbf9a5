"""How fast a person may jerk the limb into the tool before the force stop is overshot (issue 13).

The fault table's jerk moves the limb 6 cm in 0.2 s (peak speed 0.56 m/s) into the tool. Here the
same jerk (size 6 cm, toward the sensor, 5 s into the traverse) takes 0.1-0.8 s, so its peak
limb speed (1.875 size / duration, `capsim.loop.faults.Jerk`) runs from 1.1 m/s down to 0.14 m/s, in
every scenario, with the shipped estimator of the scenario's cover (participant 1, trial 0,
seed 0, as the fault table). Each cell reports the largest 100 Hz F/T sample and the peak over
every 2 ms physics step against the threshold + 1 N.

    python experiments/jerk_envelope.py [--out experiments/results] [--workers 1]
        [--gown-model assets/estimator_gown.pt] [--wet-cloth-model assets/estimator_wet_cloth.pt]
        [--arm-gains soft-pd]

writes OUT/jerk_envelope.{json,md,png} (about 3 minutes on one core: most trials end at the force stop).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from fault_table import arguments, run_cells  # noqa: E402
from sweep_reports import write_report  # noqa: E402

from capsim.loop.trial import SCENARIOS  # noqa: E402

SIZE = 0.06
DURATIONS = (0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8)


def peak_speed(duration: float) -> float:
    """Peak limb speed (m/s) of the quintic jerk of SIZE over `duration`."""
    return 1.875 * SIZE / duration


def report(cells: list[dict], arm_gains: str) -> list[str]:
    lines = [
        "# Jerk envelope",
        "",
        f"The limb jerked {100 * SIZE:.0f} cm toward the sensor 5 s into the traverse, over 0.1-0.8 s; the shipped "
        f"model of each scenario's cover; the arm's joint gains `{arm_gains}`; participant 1, trial 0, seed 0. "
        "`python experiments/jerk_envelope.py` "
        "writes this file, jerk_envelope.json and jerk_envelope.png.",
        "",
        "| scenario | duration s | peak limb speed m/s | stop | max force N (100 Hz) | peak force N (500 Hz) | limit N |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        over = "" if c["within_limit"] else " **over**"
        lines.append(f"| {c['scenario']} | {c['duration_s']:g} | {c['peak_speed_m_s']:.2f} | {c['stop']} "
                     f"| {c['max_force_n']:.2f} | {c['peak_force_n']:.2f}{over} | {c['limit_n']:g} |")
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
    args, models = arguments(__doc__.splitlines()[0])
    jobs = [dict(scenario=name, estimator="model", model=str(models[scenario.cover]),
                 fault=f"jerk:duration={duration},size={SIZE}", duration_s=duration)
            for name, scenario in SCENARIOS.items() for duration in DURATIONS]
    cells = [{**cell, "duration_s": job["duration_s"], "peak_speed_m_s": peak_speed(job["duration_s"])}
             for cell, job in zip(run_cells(jobs, args.workers, "jerk envelope", args.arm_gains), jobs)]
    for cell in cells:
        cell.pop("events")
    write_report(args.out, "jerk_envelope", figure(cells), {"size_m": SIZE, "arm_gains": args.arm_gains, "cells": cells},
                 report(cells, args.arm_gains))

if __name__ == "__main__":
    main()
