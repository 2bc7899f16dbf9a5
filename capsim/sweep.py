"""A grid of evaluate runs on Ray: `python -m capsim.sweep SPEC.toml --out DIR [--address ADDRESS]`.

The spec (TOML) names the task, the options every cell shares and the grid axes::

    task = "dressing"                      # or "bathing": evaluate's positional task

    [fixed]                                # evaluate options, the same in every cell
    scenarios = ["dressing-static"]
    participants = 1
    trials = 1
    estimator = "ground-truth"

    [grid]                                 # each a non-empty list: cells = their Cartesian product
    seed = [0, 1]

Any option of `python -m capsim.evaluate` can be fixed or a grid axis (the seed, the estimator,
the world parameters it exposes), with no change here: key `foo_bar = value` becomes
`--foo-bar value`; `true` becomes `--foo-bar`, and `false` or `[]` leaves it out; a list becomes the
flag repeated for an append flag (`--fault a --fault b`), values after one flag for nargs
flags, and one comma list otherwise (a plural key finds the singular flag where evaluate has no
plural one). A grid value may itself be a list (one cell's list). Relative
paths (`model = "..."`) are made absolute against the current folder. `out` and `workers`
belong to the sweep (each cell runs with `--workers 1`; Ray gives the parallelism).

Cells are enumerated in a deterministic order: the grid axes in the spec's order, the last
varying fastest. Each cell runs as one Ray task: evaluate's arguments with
`--out DIR/cells/NAME` (NAME: the cell's values and a hash of its task and options); its result
is written atomically to `DIR/cells/NAME/cell.json`. A cell whose cell.json exists with the same
task and options is skipped on a rerun; a failed cell is reported with its error line, writes no
cell.json (a rerun tries it again) and makes the command exit 1 once the others are done.

Outputs in DIR: cells/ (one folder per cell: cell.json and evaluate's own outputs),
sweep.json (`{"task", "fixed", "grid", "cells": [{"params", "scenarios"}], "failed": [...]}`,
params holding every option of the cell, fixed and grid), sweep.md (a row per cell and
scenario) and sweep_AXIS.png (success rate against each numeric grid axis, one line per
scenario, the other axes pooled).

Ray is an optional extra (`pip install 'capsim[sweep]'`). Without --address a local Ray is
started with one CPU per core; with --address the cells run on that cluster, whose nodes must
have capsim installed and see DIR at the same path for evaluate's files (the results
themselves come back through Ray). Bad input (the spec, a flag, a missing Ray) prints one line
on stderr and exits with status 2 before anything is written.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from capsim import fileio
from capsim.cli import run_command

__all__ = ["Args", "Cell", "SpecError", "Spec", "cell_argv", "load_spec", "main", "run_cell", "sweep"]

RESERVED = {"out": "the sweep gives each cell its own --out", "workers": "cells run with --workers 1 (Ray runs the cells)"}
METRICS = ("mean_distance_cm", "mean_height_cm", "mean_abs_py_cm", "mean_force_n", "max_force_n")
"""The metrics of sweep.md, where a scenario has them."""


class SpecError(ValueError):
    """A bad spec: unknown keys, a grid entry that is not a non-empty list, a bad task or value."""


@dataclass(frozen=True)
class Args:
    """The command's arguments."""

    spec: Path
    """The sweep spec (TOML, the module docstring's format)."""
    out: Path
    """Output folder: cells/, sweep.json, sweep.md, sweep_AXIS.png."""
    address: str | None = None
    """Ray cluster to run on (as `ray.init(address=...)`, e.g. "auto" or "ray://host:10001");
    None starts a local Ray on this machine."""
    num_cpus: int | None = None
    """CPUs of the local Ray (default: this machine's cores); ignored with an address."""

    def __post_init__(self) -> None:
        if self.num_cpus is not None and self.num_cpus < 1:
            raise SpecError("--num-cpus must be at least 1")


@dataclass(frozen=True)
class Cell:
    """One evaluate run of the grid."""

    task: str
    """dressing or bathing."""
    params: dict
    """Every option of the cell (fixed and grid), as in the spec."""
    axes: dict
    """The grid values of the cell (a subset of params)."""

    @property
    def name(self) -> str:
        """Stable folder name: the grid values, readable, and a hash of the task and all options."""
        digest = hashlib.sha1(json.dumps([self.task, self.params], sort_keys=True).encode()).hexdigest()[:10]
        words = "_".join(f"{k}-{_text(v)}" for k, v in self.axes.items())
        words = re.sub(r"[^A-Za-z0-9.-]+", "_", words).strip("_")[:80]
        return f"{words}-{digest}" if words else digest


@dataclass(frozen=True)
class Spec:
    """A parsed, validated spec."""

    task: str
    """dressing or bathing."""
    fixed: dict
    """Options shared by every cell."""
    grid: dict
    """Axis -> list of values."""

    def cells(self) -> list[Cell]:
        """The Cartesian product of the grid (axes in the spec's order, the last varying fastest)."""
        keys = list(self.grid)
        return [Cell(self.task, {**self.fixed, **dict(zip(keys, values))}, dict(zip(keys, values)))
                for values in itertools.product(*self.grid.values())]


def _text(value) -> str:
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)


# Evaluate's command line ---------------------------------------------------------------------


def evaluate_parser() -> argparse.ArgumentParser:
    """The parser of `python -m capsim.evaluate` (`capsim.study.evaluation.parser`), so that every flag it
    has, now or later, is a spec option."""
    from capsim.study import evaluation

    return evaluation.parser()


def _action(parser: argparse.ArgumentParser, key: str) -> argparse.Action:
    """evaluate's flag for a spec key: --foo-bar for foo_bar, or the singular flag for a plural key."""
    flags = parser._option_string_actions
    flag = "--" + key.replace("_", "-")
    if flag not in flags and flag.endswith("s") and flag[:-1] in flags:
        flag = flag[:-1]
    if flag not in flags or key in RESERVED or key == "help":
        why = RESERVED.get(key, f"python -m capsim.evaluate has no {flag}")
        raise SpecError(f"unknown option {key!r} ({why})")
    return flags[flag]


def cell_argv(task: str, params: dict, out: Path, parser: argparse.ArgumentParser | None = None) -> list[str]:
    """evaluate's argv for one cell (module docstring: how a key and a value become flags)."""
    parser = parser or evaluate_parser()
    argv = [task]
    for key, value in params.items():
        action = _action(parser, key)
        flag = action.option_strings[-1] if len(action.option_strings) == 1 else next(
            s for s in action.option_strings if s.startswith("--"))
        if isinstance(value, bool) or value == []:  # false or an empty list: the flag is left out
            argv += [flag] if value is True else []
            continue
        if action.type is Path:
            value = [str(Path(v).resolve()) for v in value] if isinstance(value, list) else str(Path(value).resolve())
        values = [str(v) for v in value] if isinstance(value, list) else [str(value)]
        if isinstance(action, argparse._AppendAction) and action.nargs not in ("*", "+"):  # extend takes a list
            argv += [item for v in values for item in (flag, v)]
        elif action.nargs in ("*", "+") or isinstance(action.nargs, int):
            argv += [flag, *values]
        else:
            argv += [flag, ",".join(values)]
    return argv + ["--out", str(out), "--workers", "1"]


# The spec -----------------------------------------------------------------------------------


def _check_value(where: str, value) -> None:
    scalar = (bool, int, float, str)
    if isinstance(value, list):
        if not all(isinstance(v, scalar) for v in value):
            raise SpecError(f"{where}: a list value may hold only strings, numbers and booleans")
    elif not isinstance(value, scalar):
        raise SpecError(f"{where}: expected a string, number, boolean or list, not {type(value).__name__}")


def load_spec(path: Path) -> Spec:
    """Read and validate a spec; every cell's argv is checked against evaluate's parser."""
    from capsim.loop.trial import TASKS

    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as error:
        raise SpecError(f"cannot read {path}: {error.strerror or error}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise SpecError(f"{path} is not valid TOML: {error}") from None
    unknown = sorted(set(data) - {"task", "fixed", "grid"})
    if unknown:
        raise SpecError(f"unknown key(s) {', '.join(map(repr, unknown))} (a spec holds task, [fixed] and [grid])")
    task = data.get("task")
    if task not in TASKS:
        raise SpecError(f"task must be one of {', '.join(map(repr, TASKS))}, not {task!r}")
    fixed, grid = data.get("fixed", {}), data.get("grid", {})
    for name, table in (("fixed", fixed), ("grid", grid)):
        if not isinstance(table, dict):
            raise SpecError(f"{name} must be a table ([{name}])")
    parser = evaluate_parser()
    for key, value in fixed.items():
        _action(parser, key)
        _check_value(f"fixed.{key}", value)
    for key, values in grid.items():
        _action(parser, key)
        if not isinstance(values, list) or not values:
            raise SpecError(f"grid.{key} must be a non-empty list of values")
        for value in values:
            _check_value(f"grid.{key}", value)
        if key in fixed:
            raise SpecError(f"{key!r} is both fixed and a grid axis")
    spec = Spec(task, fixed, grid)
    for cell in spec.cells():  # a value of the wrong type fails here, not in a Ray task
        argv = cell_argv(task, cell.params, Path("cell"), parser)
        message = io.StringIO()
        try:
            with contextlib.redirect_stderr(message):
                parser.parse_args(argv)
        except SystemExit:
            line = message.getvalue().strip().splitlines()
            raise SpecError(f"cell {cell.axes}: {line[-1] if line else 'evaluate rejects its options'}") from None
    return spec


# One cell (in a Ray worker) -----------------------------------------------------------------


def run_cell(task: str, params: dict, out: str) -> dict:
    """Run one cell as `python -m capsim.evaluate` would: {"scenarios": ..., "wall_s": ...} on
    success, {"error": LINE} when evaluate fails (its last stderr line, or the exception)."""
    from capsim.cli import run_command
    from capsim.study import evaluation

    def run(args: evaluation.Args) -> None:
        evaluation.evaluate(args, progress=False)

    start = time.perf_counter()
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(stderr):
            status = run_command(evaluation.Args, run, cell_argv(task, params, Path(out)), prog=evaluation.PROG,
                                 positional=("task",))
        if status != 0:
            lines = stderr.getvalue().strip().splitlines()
            return {"error": lines[-1] if lines else f"evaluate exited with status {status}"}
        results = json.loads((Path(out) / "results.json").read_text())
        return {"scenarios": results["scenarios"], "wall_s": round(time.perf_counter() - start, 2)}
    except BaseException as error:  # noqa: BLE001 - a cell reports its failure; the sweep goes on
        return {"error": f"{type(error).__name__}: {error}"}


# The sweep ----------------------------------------------------------------------------------


def _import_ray():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise SpecError("Ray is not installed: pip install 'capsim[sweep]'") from None
    return ray


def _done(cell: Cell, path: Path) -> dict | None:
    """The stored result of a cell, if its cell.json exists for the same task and options."""
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return stored if stored.get("task") == cell.task and stored.get("params") == cell.params else None


def sweep(args: Args, *, cell_fn: Callable[[str, dict, str], dict] | None = None, progress: bool = True) -> dict:
    """Run the spec's cells on Ray, skipping finished ones; write sweep.json, sweep.md and the
    plots. Returns sweep.json's contents plus "skipped" and "ran" counts. `cell_fn` replaces
    run_cell (a stand-in for tests; it runs in the Ray workers)."""
    from tqdm import tqdm

    spec = load_spec(args.spec)
    ray = _import_ray()
    out = args.out.resolve()
    cells = spec.cells()
    results: dict[int, dict] = {}
    todo = []
    for i, cell in enumerate(cells):
        stored = _done(cell, out / "cells" / cell.name / "cell.json")
        if stored is not None:
            results[i] = stored
        else:
            todo.append(i)
    failed: dict[int, str] = {}
    started = bool(todo) and not ray.is_initialized()
    if started:
        options = dict(include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
        if args.address:
            ray.init(address=args.address, **options)
        else:
            ray.init(address="local", num_cpus=args.num_cpus or os.cpu_count(), object_store_memory=100 * 2**20,
                     **options)
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(cell_fn or run_cell)
        pending = {remote.remote(cells[i].task, cells[i].params, str(out / "cells" / cells[i].name)): i for i in todo}
        bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc="cells", unit="cell", disable=not progress)
        with bar:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ready[0])
                cell = cells[i]
                try:
                    result = ray.get(ready[0])
                except Exception as error:  # noqa: BLE001 - a worker died or cell_fn raised
                    cause = getattr(error, "cause", None) or error  # a RayTaskError wraps the cell's exception
                    lines = str(cause).strip().splitlines() or [""]
                    result = {"error": f"{type(cause).__name__}: {lines[-1]}"}
                if "error" in result:
                    failed[i] = result["error"]
                    bar.write(f"cell {cell.name} failed: {result['error']}", file=sys.stderr)
                else:
                    results[i] = {"task": cell.task, "params": cell.params, "scenarios": result["scenarios"],
                                  "wall_s": result.get("wall_s")}
                    fileio.atomic_write_json(out / "cells" / cell.name / "cell.json", results[i])
                bar.update()
    finally:
        if started:
            ray.shutdown()
    summary = {
        "task": spec.task, "fixed": spec.fixed, "grid": spec.grid,
        "cells": [{"params": results[i]["params"], "scenarios": results[i]["scenarios"]} for i in sorted(results)],
        "failed": [{"params": cells[i].params, "error": failed[i]} for i in sorted(failed)],
    }
    fileio.atomic_write_json(out / "sweep.json", summary)
    fileio.atomic_write_text(out / "sweep.md", markdown(spec, summary))
    plot(spec, summary, out)
    return {**summary, "skipped": len(cells) - len(todo), "ran": len(todo)}


# Report -------------------------------------------------------------------------------------


def _number(value) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.2f}"


def markdown(spec: Spec, summary: dict) -> str:
    """sweep.md: one row per cell and scenario."""
    axes = list(spec.grid)
    rows = [(cell, name, row) for cell in summary["cells"] for name, row in cell["scenarios"].items()]
    metrics = [m for m in METRICS if any(m in row for _, _, row in rows)]
    fixed = ", ".join(f"{k} = {_text(v)}" for k, v in spec.fixed.items()) or "none"
    lines = [f"# Sweep: {spec.task}", "", f"Fixed: {fixed}. Cells: {len(summary['cells'])} done, "
             f"{len(summary['failed'])} failed.", "",
             "| " + " | ".join([*axes, "scenario", "success", *metrics]) + " |",
             "|" + "---|" * (len(axes) + 2 + len(metrics))]
    for cell, name, row in rows:
        lines.append("| " + " | ".join([*(_text(cell["params"][a]) for a in axes), name,
                                        f"{row.get('successes')}/{row.get('trials')}",
                                        *(_number(row.get(m)) for m in metrics)]) + " |")
    if summary["failed"]:
        lines += ["", "Failed cells:", ""]
        for failure in summary["failed"]:
            where = ", ".join(f"{a} = {_text(failure['params'][a])}" for a in axes)
            lines.append(f"- {where}: {failure['error']}")
    return "\n".join(lines) + "\n"


def plot(spec: Spec, summary: dict, out: Path) -> list[Path]:
    """sweep_AXIS.png for each numeric grid axis: success rate (successes / trials of the cells at
    each value, the other axes pooled) against the axis, one line per scenario."""
    axes = [a for a, values in spec.grid.items()
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)]
    if not axes or not summary["cells"]:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(n for cell in summary["cells"] for n in cell["scenarios"]))
    paths = []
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
        path = out / f"sweep_{re.sub(r'[^A-Za-z0-9._-]+', '_', axis)}.png"
        fileio.atomic_write_with(path, lambda handle: figure.savefig(handle, format="png", dpi=120))
        plt.close(figure)
        paths.append(path)
    return paths


# The command --------------------------------------------------------------------------------


def _run(args: Args) -> int:
    summary = sweep(args)
    print(f"{len(summary['cells'])} cell(s) done ({summary['skipped']} skipped, {summary['ran']} run), "
          f"{len(summary['failed'])} failed: {args.out / 'sweep.json'}")
    return 1 if summary["failed"] else 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (1 when a cell failed)."""
    try:
        return run_command(Args, _run, argv, prog="python -m capsim.sweep", positional=("spec",), errors=(SpecError,),
                           description="Run a grid of capsim.evaluate configurations as Ray tasks (module docstring: "
                           "the spec format); resumable, aggregated into OUT/sweep.json, sweep.md and sweep_AXIS.png.")
    except SystemExit as stop:  # a malformed command line (one line on stderr already) or --help
        return int(stop.code or 0)
    except KeyboardInterrupt:
        print("python -m capsim.sweep: interrupted (finished cells are kept; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
