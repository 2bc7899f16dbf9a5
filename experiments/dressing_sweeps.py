"""Where capacitive servoing breaks in dressing: the sweeps of experiments/sweeps/ in one report.

Reads the sweep.json of each dressing sweep (run with `python -m capsim.sweep SPEC --out
SWEEPS/NAME`, as `bash experiments/reproduce.sh` does) and writes dressing_sweeps.json,
dressing_sweeps.md (one table per sweep: success and the paper's metrics for every value of
its axis) and dressing_sweeps.png (success against each axis) into --out.

    python experiments/dressing_sweeps.py [--sweeps runs/sweeps] [--out experiments/results]

A sweep that has not been run is left out (and named on stderr).
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from sweep_reports import arguments, load_sweeps, write_report  # noqa: E402

from capsim.world import human  # noqa: E402

SWEEPS = {
    "dressing_speed_ground_truth": ("motion_period", "arm motion's main period (s)", "ground truth"),
    "dressing_speed_model": ("motion_period", "arm motion's main period (s)", "model"),
    "dressing_drift_pin": ("drift_pin", "each pin's own drift (counts)", "model"),
    "dressing_drift_gain": ("drift_gain", "drift common to the pins (fraction)", "model"),
    "dressing_sleeve_ground_truth": ("sleeve_radius", "sleeve opening radius (m)", "ground truth"),
    "dressing_loop_ablation": ("loop_off", "loop option switched off", "model"),
    "dressing_arm_gains": ("arm_gains", "arm joint gain set (capsim.world.robot.ARM_GAINS)", "ground truth"),
}
"""Sweep name -> (its axis, the axis label, the estimator)."""
METRICS = ("mean_distance_cm", "mean_height_cm", "mean_abs_py_cm", "mae_theta_z_deg", "max_force_n")


def _label(value) -> str:
    if isinstance(value, list):
        return ", ".join(value) if value else "none (all on)"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _rows(sweep: dict, axis: str) -> list[dict]:
    """One row per cell and scenario: the axis value, successes/trials and the metrics."""
    rows = []
    for cell in sweep["cells"]:
        for scenario, result in cell["scenarios"].items():
            rows.append({"value": cell["params"][axis], "scenario": scenario, "successes": result["successes"],
                         "trials": result["trials"], **{m: result.get(m) for m in METRICS}})
    return rows


def _table(rows: list[dict], axis_label: str) -> list[str]:
    lines = [f"| {axis_label} | scenario | success | distance cm | height cm | mean abs p_y est cm | "
             "theta_z MAE deg | max force N |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[m]:.1f}" if isinstance(r[m], (int, float)) else "-" for m in METRICS]
        lines.append(f"| {_label(r['value'])} | {r['scenario']} | {r['successes']}/{r['trials']} | "
                     + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = arguments(__doc__.splitlines()[0], argv)

    report, md = {}, ["# Dressing sweeps", "",
                      "Each sweep varies one world parameter (or switches off one loop option) with the rest at its "
                      "default; 1 trial per participant and value (4 participants or, where the spec says so, 2). Specs: experiments/sweeps/. "
                      f"Default motion period {human.MOTION_PERIOD:g} s. A period of 40 / 20 / 13.3 / 10 s moves the "
                      "hand at 2.4-4.5 / 7.4-9.2 / 11-15 / 15-21 cm/s at its fastest and 1.4 / 3.2 / 4.9 / 6.7 cm/s "
                      "on average (participant1, 8 vertical and 8 lateral seeded motions).", ""]
    for name, sweep in load_sweeps(args.sweeps, SWEEPS).items():
        axis, axis_label, estimator = SWEEPS[name]
        rows = _rows(sweep, axis)
        report[name] = {"axis": axis, "estimator": estimator, "rows": rows}
        md += [f"## {name} ({estimator})", "", *_table(rows, axis_label), ""]
    if not report:
        print("no sweep found", file=sys.stderr)
        return 2

    plotted = [n for n in report if report[n]["axis"] != "loop_off"]
    figure, axes = plt.subplots(1, len(plotted), figsize=(4.2 * len(plotted), 3.4), squeeze=False)
    for ax, name in zip(axes[0], plotted):
        entry = report[name]
        for scenario in sorted({r["scenario"] for r in entry["rows"]}):
            points = sorted((r["value"], r["successes"] / r["trials"]) for r in entry["rows"] if r["scenario"] == scenario)
            ax.plot(*zip(*points), marker="o", label=scenario)
        ax.set(title=f"{name.removeprefix('dressing_')}\n({entry['estimator']})", xlabel=SWEEPS[name][1],
               ylabel="success rate", ylim=(-0.05, 1.05))
        ax.legend(fontsize=7)
    figure.tight_layout()
    write_report(args.out, "dressing_sweeps", figure, report, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
