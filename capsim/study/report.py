"""A study's report: results.md (the simulated table beside the paper's numbers) and the paper's
figures (distance.png, tracking.png, force.png), from `capsim.study.evaluation`'s results and trials."""

from __future__ import annotations

import io
import math
import warnings

import numpy as np

from capsim.loop.trial import SCENARIOS

__all__ = ["FIGURES", "PAPER", "draw_figures", "report"]

PAPER = {
    "dressing-static": {"successes": 8, "trials": 8, "note": "4-6 cm from the arm surface"},
    "dressing-vertical": {"successes": 8, "trials": 8, "mean_height_cm": 4.9},
    "dressing-lateral": {"successes": 8, "trials": 8, "mean_abs_py_cm": 2.6},
    "bathing-leg": {"successes": 6, "trials": 8, "note": "mean force < 6 N, continuous contact"},
    "bathing-arm": {"successes": 7, "trials": 8, "note": "mean force < 6 N, continuous contact"},
}
"""The paper's numbers (Sec. IV)."""


def _cell(value, digits: int = 1) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.{digits}f}"


def report(results: dict) -> str:
    """results.md: the simulated table of results.json's dict beside the paper's numbers."""
    config = results["config"]
    tables = {results["estimator"]: results["scenarios"],
              **{k: v["scenarios"] for k, v in results.get("baselines", {}).items()}}
    lines = [
        f"# capsim evaluate {config['task']}",
        "",
        f"{config['participants']} participant(s) x {config['trials']} trial(s) per scenario, seed {config['seed']}; "
        f"estimators: {', '.join(tables)}. Paper: Erickson et al., ICORR 2019, Sec. IV "
        "(8 trials per scenario).",
        "",
        "| scenario | estimator | success | paper | distance cm (mean +- std) | height cm | mean abs p_y est cm "
        "| force N mean / max | force stops | paper notes |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in config["scenarios"]:
        paper = PAPER[name]
        notes = ", ".join([f"height {paper['mean_height_cm']} cm" if "mean_height_cm" in paper else "",
                           f"mean abs p_y {paper['mean_abs_py_cm']} cm" if "mean_abs_py_cm" in paper else "",
                           paper.get("note", "")]).strip(", ")
        for estimator, table in tables.items():
            row = table[name]
            lines.append(
                f"| {name} | {estimator} | {row['successes']}/{row['trials']} | {paper['successes']}/{paper['trials']} "
                f"| {_cell(row['mean_distance_cm'])} +- {_cell(row['std_distance_cm'])} "
                f"| {_cell(row['mean_height_cm'])} "
                f"| {_cell(row['mean_abs_py_cm'])} | {_cell(row['mean_force_n'])} / {_cell(row['max_force_n'])} "
                f"| {row['force_stops']} | {notes} |"
            )
    bathing = [n for n in config["scenarios"] if "powder_removed_by_band_cm" in results["scenarios"][n]]
    if bathing:
        lines += ["", "The powder (fraction wiped, mean over the trials; success asks for all of the +-2 cm band at "
                  "the trial's threshold): by band at 0 Pa (touch) / at 667 Pa (5 mmHg), by distance from the top "
                  "line at 0 Pa, how much of the time the cloth touched the skin, and the traverses that ended in a "
                  "stall short of the end:", "",
                  "| scenario | estimator | +-1 cm | +-2 cm | +-3 cm | by arc 0 / 1 / 2 / 3 cm | cloth contact | stalls |",
                  "|---|---|---|---|---|---|---|---|"]
        for name in bathing:
            for estimator, table in tables.items():
                row = table[name]
                bands = " | ".join(f"{_cell(b.get('0'), 2)} / {_cell(b.get('667'), 2)}"
                                   for b in row["powder_removed_by_band_cm"].values())
                arc = " / ".join(_cell(v, 2) for v in row["powder_removed_by_arc_cm"].values())
                lines.append(f"| {name} | {estimator} | {bands} | {arc} | {_cell(row['cloth_contact_fraction'], 3)} "
                             f"| {row['stalls']} |")
    lines += [
        "",
        "Estimation error during the trials (mean absolute error against the scene's label):",
        "",
        "| scenario | estimator | p_y cm | p_z cm | theta_y deg | theta_z deg |",
        "|---|---|---|---|---|---|",
    ]
    for name in config["scenarios"]:
        for estimator, table in tables.items():
            row = table[name]
            lines.append(f"| {name} | {estimator} | {_cell(row['mae_p_y_cm'], 2)} | {_cell(row['mae_p_z_cm'], 2)} "
                         f"| {_cell(row['mae_theta_y_deg'])} | {_cell(row['mae_theta_z_deg'])} |")
    lines += ["", "Figures (for the scenarios run): distance.png, tracking.png (dressing with motion), force.png "
              "(bathing). Every trial: trials.json.", ""]
    return "\n".join(lines)


FIGURES = ("distance.png", "tracking.png", "force.png")
"""The figures `draw_figures` may write."""


def _png(figure) -> bytes:
    """The figure as PNG bytes; the figure is closed."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    try:
        figure.savefig(buffer, format="png", dpi=120)
    finally:
        plt.close(figure)
    return buffer.getvalue()


def draw_figures(trials: list[dict]) -> dict[str, bytes]:
    """The paper's figures for the scenarios run: distance.png (distance to the limb surface along the
    traverse, mean +- 1 std over trials), tracking.png (vertical and lateral tracking of one trial) and
    force.png (force over the wipe): name -> PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(t["metrics"]["scenario"] for t in trials))
    pngs: dict[str, bytes] = {}
    if not names:
        return pngs
    bins = np.arange(0.0, 0.80, 0.01)
    figure, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        curves = []
        for t in (t for t in trials if t["metrics"]["scenario"] == name):
            where = np.digitize(t["series"]["progress_m"], bins)
            distance = np.array(t["series"]["distance_m"])
            curves.append([distance[where == k].mean() if np.any(where == k) else np.nan for k in range(1, len(bins))])
        curves = 100 * np.array(curves)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # bins no trial reached
            mean, std = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
        x = 100 * bins[1:]
        ax.plot(x, mean, color="C0")
        ax.fill_between(x, mean - std, mean + std, color="C0", alpha=0.3)
        ax.set(title=name, xlabel="distance along the traverse (cm)", ylabel="distance to the limb surface (cm)")
    figure.tight_layout()
    pngs["distance.png"] = _png(figure)

    panels = [(n, k) for n, k in (("dressing-vertical", 1), ("dressing-lateral", 0)) if n in names]
    if panels:
        figure, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.2), squeeze=False)
        for ax, (name, k) in zip(axes[0], panels):
            series = next(t for t in trials if t["metrics"]["scenario"] == name)["series"]
            t = np.array(series["tick_time_s"])
            position = np.array(series["tick_sensor_position_m"])
            if k == 1:  # vertical: world z
                effector, what = position[:, 2], "vertical position"
            else:  # lateral: along the sensor's horizontal y axis at the start
                side = np.array(series["tick_sensor_y_axis"])[0] * [1.0, 1.0, 0.0]
                effector, what = position @ (side / np.linalg.norm(side)), "lateral position"
            effector = 100 * (effector - effector[0])
            ax.plot(t, effector, label="end effector (kinematics)", color="C0")
            ax.plot(t, effector - 100 * np.array(series["estimate"])[:, k], label="arm (estimated)", color="C1")
            ax.plot(t, effector - 100 * np.array(series["truth"])[:, k], label="arm (true)", color="k", ls="--")
            ax.set(title=f"{name}: {what}", xlabel="time (s)", ylabel="cm (from the start)")
            ax.legend(fontsize=7)
        figure.tight_layout()
        pngs["tracking.png"] = _png(figure)

    wiped = [n for n in names if SCENARIOS[n].task.name == "bathing"]
    if wiped:
        figure, axes = plt.subplots(1, len(wiped), figsize=(5 * len(wiped), 3.2), squeeze=False)
        for ax, name in zip(axes[0], wiped):
            for t in (t for t in trials if t["metrics"]["scenario"] == name):
                ax.plot(100 * np.array(t["series"]["progress_m"]), t["series"]["force_n"], lw=0.8, alpha=0.7)
            ax.set(title=name, xlabel="distance along the traverse (cm)", ylabel="force (N)")
        figure.tight_layout()
        pngs["force.png"] = _png(figure)
    return pngs
