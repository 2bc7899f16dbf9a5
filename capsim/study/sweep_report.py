"""A sweep's report: sweep.md (a row per cell and scenario) and sweep_AXIS.png (success rate
against each numeric grid axis), from sweep.json's contents (`capsim.study.sweeps`)."""

from __future__ import annotations

import io
import math
import re

__all__ = ["METRICS", "markdown", "plot", "text"]

METRICS = ("mean_distance_cm", "mean_height_cm", "mean_abs_py_cm", "mean_force_n", "max_force_n")
"""The metrics of sweep.md, where a scenario has them."""


def text(value) -> str:
    """A spec value as written in names and tables (a list as a comma list)."""
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)


def _number(value) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.2f}"


def markdown(spec, summary: dict) -> str:
    """sweep.md of `spec` (a `capsim.study.sweeps.Spec`): one row per cell and scenario."""
    axes = list(spec.grid)
    rows = [(cell, name, row) for cell in summary["cells"] for name, row in cell["scenarios"].items()]
    metrics = [m for m in METRICS if any(m in row for _, _, row in rows)]
    fixed = ", ".join(f"{k} = {text(v)}" for k, v in spec.fixed.items()) or "none"
    lines = [f"# Sweep: {spec.task}", "", f"Fixed: {fixed}. Cells: {len(summary['cells'])} done, "
             f"{len(summary['failed'])} failed.", "",
             "| " + " | ".join([*axes, "scenario", "success", *metrics]) + " |",
             "|" + "---|" * (len(axes) + 2 + len(metrics))]
    for cell, name, row in rows:
        lines.append("| " + " | ".join([*(text(cell["params"][a]) for a in axes), name,
                                        f"{row.get('successes')}/{row.get('trials')}",
                                        *(_number(row.get(m)) for m in metrics)]) + " |")
    if summary["failed"]:
        lines += ["", "Failed cells:", ""]
        for failure in summary["failed"]:
            where = ", ".join(f"{a} = {text(failure['params'][a])}" for a in axes)
            lines.append(f"- {where}: {failure['error']}")
    return "\n".join(lines) + "\n"


def plot(spec, summary: dict) -> dict[str, bytes]:
    """sweep_AXIS.png for each numeric grid axis of `spec`: success rate (successes / trials of the
    cells at each value, the other axes pooled) against the axis, one line per scenario; name -> PNG
    bytes."""
    axes = [a for a, values in spec.grid.items()
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)]
    if not axes or not summary["cells"]:
        return {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(n for cell in summary["cells"] for n in cell["scenarios"]))
    pngs = {}
    for axis in axes:
        figure, ax = plt.subplots(figsize=(5, 3.2))
        for name in names:
            counts: dict[float, list[int]] = {}
            for cell in summary["cells"]:
                row = cell["scenarios"].get(name)
                if row:
                    tally = counts.setdefault(cell["params"][axis], [0, 0])
                    tally[0] += row["successes"]
                    tally[1] += row["trials"]
            x = sorted(k for k in counts if counts[k][1])
            ax.plot(x, [counts[k][0] / counts[k][1] for k in x], marker="o", label=name)
        ax.set(xlabel=axis, ylabel="success rate", ylim=(-0.05, 1.05), title=f"{spec.task}: success against {axis}")
        if names:
            ax.legend(fontsize=7)
        figure.tight_layout()
        name = f"sweep_{re.sub(r'[^A-Za-z0-9._-]+', '_', axis)}.png"
        buffer = io.BytesIO()
        try:
            figure.savefig(buffer, format="png", dpi=120)
        finally:
            plt.close(figure)
        pngs[name] = buffer.getvalue()
    return pngs
