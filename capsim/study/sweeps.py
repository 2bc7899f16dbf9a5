"""A grid of evaluate runs on Ray (`python -m capsim.sweep SPEC.toml --out DIR`).

The spec (TOML) names the task, the options every cell shares and the grid axes::

    task = "dressing"                      # or "bathing": evaluate's task

    [fixed]                                # evaluate options, the same in every cell
    scenarios = ["dressing-static"]
    participants = 1
    trials = 1
    estimator = "ground-truth"

    [grid]                                 # each a non-empty list: cells = their Cartesian product
    seed = [0, 1]

Any field of evaluate's arguments (`capsim.study.evaluation.Args`: the seed, the estimator, the
world parameters) can be fixed or a grid axis, with no change here: key `foo_bar` sets the field
`foo_bar` (evaluate's `--foo-bar`), and a plural key finds the singular field where there is no
plural one (`faults` sets `fault`). A value has the field's type: true or false for a switch, an
integer, a number, a string (a path is made absolute against the current folder), and for a list
field a list or one string. A grid value may itself be a list (one cell's list). `out` and
`workers` belong to the sweep (each cell runs with one worker; Ray gives the parallelism).

Cells are enumerated in a deterministic order: the grid axes in the spec's order, the last
varying fastest. Every cell's arguments are built and checked as evaluate checks them (its
bounds, the fault specifications, the checkpoint, the sensor model) before Ray starts: one bad
cell stops the sweep with one line, before anything is written. Each cell then runs as one Ray
task, `evaluate` with `--out DIR/cells/NAME` (NAME: the cell's values and a hash of its task and
options); its result is written atomically to `DIR/cells/NAME/cell.json`. A cell whose cell.json
exists with the same task and options is skipped on a rerun; a failed cell is reported with its
error line, writes no cell.json (a rerun tries it again) and makes the command exit 1 once the
others are done.

Outputs in DIR: cells/ (one folder per cell: cell.json and evaluate's own outputs), and, written
as a set (`capsim.fileio.atomic_write_set`: on a full disk none of the new ones remain, the older ones stay),
sweep.json (`{"task", "fixed", "grid", "cells": [{"params", "scenarios"}], "failed": [...]}`,
params holding every option of the cell, fixed and grid), sweep.md and sweep_AXIS.png
(`capsim.study.sweep_report`); an older sweep's plot for an axis no longer in the grid goes. A full disk while cells finish stops the sweep (exit 2); the
cell.json files already written are complete and a rerun skips them.

Ray is an optional extra (`pip install 'capsim[sweep]'`). Without an address a local Ray is
started with one CPU per core; with one the cells run on that cluster, whose nodes must have
capsim installed and see DIR at the same path for evaluate's files (the results themselves come
back through Ray).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import os
import re
import sys
import time
import tomllib
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from capsim import fileio
from capsim.errors import ConfigurationError
from capsim.loop.trial import TASKS
from capsim.study import evaluation
from capsim.study.sweep_report import markdown, plot, text

__all__ = ["Cell", "Spec", "SpecError", "cell_args", "load_spec", "plan", "run_cell", "sweep"]

RESERVED = {"out": "the sweep gives each cell its own --out", "workers": "cells run with --workers 1 (Ray runs the cells)",
            "task": "the spec's top-level task names it"}


class SpecError(ConfigurationError):
    """A bad spec: unknown keys, a grid entry that is not a non-empty list, a bad task or value, a
    cell evaluate would refuse."""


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
        words = "_".join(f"{k}-{text(v)}" for k, v in self.axes.items())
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


# Evaluate's arguments -----------------------------------------------------------------------


def _field(key: str, cls: type) -> str:
    """The field of `cls` a spec key sets: the same name, or the singular of a plural key."""
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    name = key if key in fields else key[:-1] if key.endswith("s") and key[:-1] in fields else None
    if name is None or key in RESERVED or name in RESERVED:
        why = RESERVED.get(key) or RESERVED.get(name or "") or f"python -m capsim.evaluate has no --{key.replace('_', '-')}"
        raise SpecError(f"unknown option {key!r} ({why})")
    return name


def _value(key: str, kind, value):
    """A spec value as a field of type `kind` (module docstring); SpecError if it is not one."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        kind = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is tuple:
        return tuple(_value(key, args[0], v) for v in (value if isinstance(value, list) else [value]))
    expected = {bool: "true or false", int: "an integer", float: "a number", str: "a string", Path: "a path"}.get(kind)
    if expected is None:  # a type without a spec form: the field's own checks judge the value
        return value
    fits = (isinstance(value, bool) if kind is bool else
            isinstance(value, (int, float)) and not isinstance(value, bool) if kind is float else
            isinstance(value, int) and not isinstance(value, bool) if kind is int else isinstance(value, str))
    if not fits:
        raise SpecError(f"{key} must be {expected}, not {value!r}")
    return float(value) if kind is float else Path(value).resolve() if kind is Path else value


def cell_args(task: str, params: dict, out: Path, cls: type = evaluation.Args):
    """evaluate's arguments (`cls`) for one cell: the spec's options, `out` and one worker. Args'
    own checks apply (ConfigurationError); a key or value that fits no field is a SpecError."""
    hints = typing.get_type_hints(cls)
    options = {}
    for key, value in params.items():
        name = _field(key, cls)
        options[name] = _value(key, hints[name], value)
    return cls(task=task, **options, out=out, workers=1)


def plan(spec: Spec, out: Path) -> list[tuple[Cell, evaluation.Args]]:
    """Every cell with its evaluate arguments (--out out/cells/NAME), each checked as evaluate checks
    it before writing anything (`capsim.study.evaluation.check`); SpecError naming the first cell
    that fails."""
    cells = []
    for cell in spec.cells():
        try:
            args = cell_args(spec.task, cell.params, out / "cells" / cell.name)
            evaluation.check(args)
        except ConfigurationError as error:
            where = f"cell {cell.axes}: " if cell.axes else ""
            raise SpecError(f"{where}{' '.join(str(error).split())}") from None
        cells.append((cell, args))
    return cells


# The spec -----------------------------------------------------------------------------------


def _check_value(where: str, value) -> None:
    scalar = (bool, int, float, str)
    if isinstance(value, list):
        if not all(isinstance(v, scalar) for v in value):
            raise SpecError(f"{where}: a list value may hold only strings, numbers and booleans")
    elif not isinstance(value, scalar):
        raise SpecError(f"{where}: expected a string, number, boolean or list, not {type(value).__name__}")


def load_spec(path: Path) -> Spec:
    """Read a spec and check its form: its keys, tables and the options they name (`plan` checks
    the cells)."""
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
    for key, value in fixed.items():
        _field(key, evaluation.Args)
        _check_value(f"fixed.{key}", value)
    for key, values in grid.items():
        _field(key, evaluation.Args)
        if not isinstance(values, list) or not values:
            raise SpecError(f"grid.{key} must be a non-empty list of values")
        for value in values:
            _check_value(f"grid.{key}", value)
        if key in fixed:
            raise SpecError(f"{key!r} is both fixed and a grid axis")
    return Spec(task, fixed, grid)


# One cell (in a Ray worker) -----------------------------------------------------------------


def run_cell(args: evaluation.Args) -> dict:
    """Run one cell's evaluate: {"scenarios": ..., "wall_s": ...} on success, {"error": LINE} when
    it fails (evaluate's error line, or the exception)."""
    start = time.perf_counter()
    try:
        results = evaluation.evaluate(args, progress=False)
    except ConfigurationError as error:
        return {"error": f"{evaluation.PROG}: error: {' '.join(str(error).split())}"}
    except Exception as error:  # noqa: BLE001 - a cell reports its failure; the sweep goes on
        return {"error": f"{type(error).__name__}: {error}"}
    return {"scenarios": results["scenarios"], "wall_s": round(time.perf_counter() - start, 2)}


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


def _start_ray(ray, address: str | None, num_cpus: int | None) -> None:
    options = dict(include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    if address:
        ray.init(address=address, **options)
    else:
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), object_store_memory=100 * 2**20, **options)


def sweep(spec_path: Path, out: Path, *, address: str | None = None, num_cpus: int | None = None,
          cell_fn: Callable[[evaluation.Args], dict] | None = None, progress: bool = True) -> dict:
    """Run the spec's cells on Ray (`address`, or a local Ray of `num_cpus`), skipping finished ones;
    write sweep.json, sweep.md and the plots. Returns sweep.json's contents plus "skipped" and "ran"
    counts. Every cell is checked before Ray starts (`plan`). `cell_fn` replaces run_cell (a
    stand-in for tests; it runs in the Ray workers)."""
    from tqdm import tqdm

    spec = load_spec(spec_path)
    out = Path(out).resolve()
    if out.exists() and not out.is_dir():
        raise SpecError(f"--out {out} exists and is not a folder")
    cells = plan(spec, out)
    ray = _import_ray()
    results: dict[int, dict] = {}
    todo = []
    for i, (cell, _) in enumerate(cells):
        stored = _done(cell, out / "cells" / cell.name / "cell.json")
        if stored is not None:
            results[i] = stored
        else:
            todo.append(i)
    failed: dict[int, str] = {}
    started = bool(todo) and not ray.is_initialized()
    if started:
        _start_ray(ray, address, num_cpus)
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(cell_fn or run_cell)
        pending = {remote.remote(cells[i][1]): i for i in todo}
        bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc="cells", unit="cell", disable=not progress)
        with bar:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ready[0])
                cell = cells[i][0]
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
                    _write(fileio.atomic_write_json, out, out / "cells" / cell.name / "cell.json", results[i])
                bar.update()
    finally:
        if started:
            ray.shutdown()
    summary = {
        "task": spec.task, "fixed": spec.fixed, "grid": spec.grid,
        "cells": [{"params": results[i]["params"], "scenarios": results[i]["scenarios"]} for i in sorted(results)],
        "failed": [{"params": cells[i][0].params, "error": failed[i]} for i in sorted(failed)],
    }
    _write(_write_summary, out, spec, summary, out)
    return {**summary, "skipped": len(cells) - len(todo), "ran": len(todo)}


def _write_summary(spec: Spec, summary: dict, out: Path) -> None:
    """sweep.json, sweep.md and sweep_AXIS.png as a set, replacing an older sweep's."""
    outputs = {"sweep.json": fileio.json_text(summary), "sweep.md": markdown(spec, summary), **plot(spec, summary)}
    older = [p for p in out.glob("sweep_*.png") if p.name not in outputs]
    fileio.atomic_write_set({out / name: content for name, content in outputs.items()})
    for path in older:
        path.unlink(missing_ok=True)


def _write(write: Callable[..., None], out: Path, *arguments) -> None:
    """Call write(*arguments); an OSError (a full disk) is a ConfigurationError of one line."""
    try:
        write(*arguments)
    except OSError as error:
        raise ConfigurationError(f"cannot write into --out {out}: {error.strerror or error}") from None
