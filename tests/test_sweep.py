"""capsim.sweep: spec validation (exit 2, one line, nothing written), the cell grid and evaluate's
arguments, the Ray path with a stand-in cell (failures, resuming), one real two-cell sweep on a local
Ray, and a full disk."""

import errno
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from capsim import fileio, sweep
from capsim.learning import estimators
from capsim.study import evaluation, sweeps

TWO_CELLS = """
task = "dressing"

[fixed]
scenarios = ["dressing-static"]
participants = 1
trials = 1
estimator = "ground-truth"

[grid]
seed = [0, 1]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


# The spec ------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, message", [
    ('task = "dressing"\nname = "x"\n', "unknown key(s) 'name'"),
    ('task = "cooking"\n', "task must be one of"),
    ('[fixed]\ntrials = 1\n', "task must be one of"),
    ('task = "dressing"\n[fixed]\nno_such_flag = 3\n', "unknown option 'no_such_flag'"),
    ('task = "dressing"\n[grid]\nno_such_flag = [1, 2]\n', "unknown option 'no_such_flag'"),
    ('task = "dressing"\n[grid]\nseed = 3\n', "grid.seed must be a non-empty list"),
    ('task = "dressing"\n[grid]\nseed = []\n', "grid.seed must be a non-empty list"),
    ('task = "dressing"\n[fixed]\nout = "x"\n', "unknown option 'out'"),
    ('task = "dressing"\n[grid]\nworkers = [1, 2]\n', "unknown option 'workers'"),
    ('task = "dressing"\n[fixed]\nseed = 1\n[grid]\nseed = [1, 2]\n', "'seed' is both fixed and a grid axis"),
    ('task = "dressing"\n[grid]\ntrials = ["many"]\n', "cell {'trials': 'many'}: trials must be an integer, not 'many'"),
    ('task = "dressing"\n[fixed]\nparticipants = 9\n', "--participants must be an integer 1-4, got 9"),
    ('task = "dressing"\n[grid]\nparticipants = [1, 9]\n', "cell {'participants': 9}: --participants must be"),
    ('task = "dressing"\n[grid]\nfault = ["dropout", "glitch"]\n', "cell {'fault': 'glitch'}: --fault: unknown fault"),
    ('task = "dressing"\n[fixed]\nmodel = "missing.pt"\n', "no checkpoint at"),
    ('task = "dressing"\n[fixed]\nrecord = "yes"\n', "record must be true or false, not 'yes'"),
    ('task = "dressing"\n[fixed]\ntask = "bathing"\n', "unknown option 'task'"),
    ('task = "dressing"\n[fixed]\ntrials = {a = 1}\n', "fixed.trials: expected a string, number"),
    ('task = "dressing"\nfixed = 3\n', "fixed must be a table"),
    ('task = "dressing\n', "is not valid TOML"),
])
def test_a_bad_spec_is_one_line_and_exit_2_before_anything_is_written(tmp_path, capsys, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "ray", None)  # Ray is not even imported: every cell is checked first
    out = tmp_path / "out"
    assert sweep.main([str(write(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("python -m capsim.sweep: error: ")
    assert message in err
    assert not out.exists()


def test_a_missing_spec_or_ray_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    assert sweep.main([str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    assert sweep.main([str(write(tmp_path, TWO_CELLS)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'capsim[sweep]'" in err
    assert not out.exists()


def test_cells_are_the_grid_product_in_spec_order(tmp_path):
    spec = sweeps.load_spec(write(tmp_path, 'task = "bathing"\n[fixed]\ntrials = 1\n'
                                           '[grid]\nestimator = ["ground-truth", "open-loop"]\nseed = [0, 1, 2]\n'))
    cells = spec.cells()
    assert [(c.axes["estimator"], c.axes["seed"]) for c in cells] == [
        (e, s) for e in ("ground-truth", "open-loop") for s in (0, 1, 2)]
    assert all(c.params == {"trials": 1, **c.axes} and c.task == "bathing" for c in cells)
    names = [c.name for c in cells]
    assert len(set(names)) == 6 and names == [c.name for c in spec.cells()]  # unique and stable
    assert names[0].startswith("estimator-ground-truth_seed-0-")
    assert sweeps.Spec("bathing", {"trials": 2}, spec.grid).cells()[0].name != names[0]  # options are in the name


def test_no_grid_is_one_cell(tmp_path):
    assert len(sweeps.load_spec(write(tmp_path, 'task = "dressing"\n[fixed]\nseed = 4\n')).cells()) == 1


def test_options_become_evaluates_arguments(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = sweeps.cell_args("dressing", {"scenarios": ["dressing-static", "dressing-lateral"], "trials": 1,
                                         "record": True, "baselines": False, "model": "m.pt", "seed": 3,
                                         "motion_period": 4, "faults": "dropout:at=0"}, Path("/o"))
    assert args == evaluation.Args(task="dressing", scenarios=("dressing-static", "dressing-lateral"), trials=1,
                                   record=True, model=tmp_path / "m.pt", seed=3, motion_period=4.0,
                                   fault=("dropout:at=0",), out=Path("/o"), workers=1)
    assert isinstance(args.motion_period, float) and [f.name for f in args.faults] == ["dropout"]


def test_any_new_evaluate_field_is_an_option():
    """A dataclass like evaluate's Args with fields it may grow: a float, a list, a path, a switch."""

    @dataclass(frozen=True)
    class Grown:
        task: str
        out: Path
        workers: int = 1
        limb_speed: float = 0.1
        fault: tuple[str, ...] = ()
        drift_levels: tuple[float, ...] = ()
        table: Path | None = None
        no_ik: bool = False

    args = sweeps.cell_args("bathing", {"limb_speed": 0.05, "faults": ["dropout", "emi:level=2"],
                                        "drift_levels": [0, 0.5], "no_ik": True, "table": "/t"}, Path("o"), Grown)
    assert args == Grown("bathing", Path("o"), 1, 0.05, ("dropout", "emi:level=2"), (0.0, 0.5), Path("/t"), True)
    with pytest.raises(sweeps.SpecError, match="no --cloth-stiffness"):
        sweeps.cell_args("bathing", {"cloth_stiffness": 1.0}, Path("o"), Grown)
    with pytest.raises(sweeps.SpecError, match="limb_speed must be a number, not 'fast'"):
        sweeps.cell_args("bathing", {"limb_speed": "fast"}, Path("o"), Grown)


def test_every_cell_is_checked_with_its_checkpoint_loaded_once(tmp_path, monkeypatch):
    loads = []
    real = estimators.load_estimator
    monkeypatch.setattr(estimators, "load_estimator", lambda *a, **k: loads.append(a[0]) or real(*a, **k))
    estimators._load.cache_clear()
    spec = sweeps.load_spec(write(tmp_path, 'task = "dressing"\n[grid]\nseed = [0, 1, 2]\n'))
    cells = sweeps.plan(spec, tmp_path / "out")
    assert [args.seed for _, args in cells] == [0, 1, 2] and len(loads) == 1
    assert all(args.out == tmp_path / "out" / "cells" / cell.name and args.workers == 1 for cell, args in cells)
    assert not (tmp_path / "out").exists()


# On Ray --------------------------------------------------------------------------------------


def test_two_cells_on_a_local_ray_and_a_rerun_skips_them(tmp_path, capsys):
    """Issue 15: dressing-static, 1 participant, 1 trial, seeds 0 and 1, real evaluate, local Ray."""
    spec, out = write(tmp_path, TWO_CELLS), tmp_path / "out"
    assert sweep.main([str(spec), "--out", str(out), "--num-cpus", "2"]) == 0
    assert "2 cell(s) done (0 skipped, 2 run), 0 failed" in capsys.readouterr().out
    result = json.loads((out / "sweep.json").read_text())
    assert [c["params"]["seed"] for c in result["cells"]] == [0, 1] and result["failed"] == []
    for cell in result["cells"]:
        assert cell["params"] == {"scenarios": ["dressing-static"], "participants": 1, "trials": 1,
                                  "estimator": "ground-truth", "seed": cell["params"]["seed"]}
        row = cell["scenarios"]["dressing-static"]
        assert row["trials"] == 1 and 0 <= row["successes"] <= 1 and "mean_distance_cm" in row
    files = sorted(out.glob("cells/*/cell.json"))
    assert len(files) == 2
    assert json.loads(files[0].read_text())["scenarios"] == json.loads(
        (files[0].parent / "results.json").read_text())["scenarios"]
    table = (out / "sweep.md").read_text()
    assert "| seed | scenario | success | mean_distance_cm" in table and table.count("| dressing-static |") == 2
    assert (out / "sweep_seed.png").stat().st_size > 0

    stamps = [f.stat().st_mtime_ns for f in files]
    assert sweep.main([str(spec), "--out", str(out)]) == 0
    assert "2 cell(s) done (2 skipped, 0 run), 0 failed" in capsys.readouterr().out
    assert [f.stat().st_mtime_ns for f in sorted(out.glob("cells/*/cell.json"))] == stamps
    assert json.loads((out / "sweep.json").read_text())["cells"] == result["cells"]


def test_a_failed_cell_is_reported_and_the_others_finish(tmp_path, capsys, monkeypatch):
    """Through the same Ray path with a stand-in cell: one returns an error line, one raises."""

    def cell(args):
        if args.seed == 1:
            return {"error": "python -m capsim.evaluate: error: no such thing"}
        if args.seed == 2:
            raise RuntimeError("boom")
        return {"scenarios": {"dressing-static": {"trials": 1, "successes": 1, "mean_force_n": 0.5}}}

    monkeypatch.setattr(sweeps, "run_cell", cell)
    spec, out = write(tmp_path, 'task = "dressing"\n[grid]\nseed = [0, 1, 2]\n'), tmp_path / "out"
    assert sweep.main([str(spec), "--out", str(out), "--num-cpus", "2"]) == 1
    captured = capsys.readouterr()
    assert "1 cell(s) done (0 skipped, 3 run), 2 failed" in captured.out
    assert "failed: python -m capsim.evaluate: error: no such thing" in captured.err
    assert "failed: RuntimeError: boom" in captured.err
    result = json.loads((out / "sweep.json").read_text())
    assert [c["params"] for c in result["cells"]] == [{"seed": 0}]
    assert [f["params"]["seed"] for f in result["failed"]] == [1, 2]
    assert len(list(out.glob("cells/*/cell.json"))) == 1  # failed cells leave nothing to skip
    assert "| 0 | dressing-static | 1/1 | 0.50 |" in (out / "sweep.md").read_text()

    # A rerun retries the failed cells only; a cell.json for other options does not count as done.
    done = next(out.glob("cells/*/cell.json"))
    stored = json.loads(done.read_text())
    done.write_text(json.dumps({**stored, "params": {"seed": 99}}))
    assert sweep.main([str(spec), "--out", str(out), "--num-cpus", "2"]) == 1
    assert "(0 skipped, 3 run)" in capsys.readouterr().out
    assert json.loads(done.read_text())["params"] == {"seed": 0}


def test_a_full_disk_is_one_line_and_leaves_no_partial_summary(tmp_path, capsys, monkeypatch):
    """The cell's result and sweep.json are written, then sweep.md fails: exit 2, and neither sweep.json
    nor a temporary is left."""
    monkeypatch.setattr(sweeps, "run_cell", lambda args: {"scenarios": {"dressing-static": {"trials": 1, "successes": 1}}})
    spec, out = write(tmp_path, 'task = "dressing"\n[grid]\nseed = [0]\n'), tmp_path / "out"
    real, calls = fileio._staged, []

    def fill_up(path, write):
        calls.append(path.name)
        if len(calls) > 2:  # cell.json and sweep.json are written, sweep.md fails
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(path, write)

    monkeypatch.setattr(fileio, "_staged", fill_up)
    assert sweep.main([str(spec), "--out", str(out), "--num-cpus", "1"]) == 2
    last = capsys.readouterr().err.splitlines()[-1]  # after the progress bar
    assert last.startswith("python -m capsim.sweep: error: cannot write") and os.strerror(errno.ENOSPC) in last
    assert calls == ["cell.json", "sweep.json", "sweep.md"] and sorted(p.name for p in out.iterdir()) == ["cells"]  # the cell's own result stays
