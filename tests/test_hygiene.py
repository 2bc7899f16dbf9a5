"""Process and input hygiene (issue 13): workers end with their parent, bounds are checked before
anything is written, disk errors and an --out that is a file are one line and status 2, results are
written as a set or not at all, leftover temporary files go, results.json is byte-identical for the
same command, whatever --workers."""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from capsim import collect, evaluate, fileio
from capsim.study import evaluation

PARENT = textwrap.dedent("""
    import signal, sys, time
    from concurrent.futures import ProcessPoolExecutor
    from capsim.processes import die_with_parent, ordered_results, stop_workers

    def job(_):
        import os
        time.sleep(600)

    if __name__ == "__main__":
        # An interactive parent: a shell starts background jobs with SIGINT ignored, which Python keeps.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        pool = ProcessPoolExecutor(2, initializer=die_with_parent)
        try:
            futures = [pool.submit(job, i) for i in range(2)]
            while len(pool._processes) < 2:
                time.sleep(0.05)
            print(" ".join(str(p) for p in pool._processes), flush=True)
            list(ordered_results(futures))
        except BaseException:
            stop_workers(pool)
            raise
""")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as handle:  # a zombie is gone for our purpose
        return handle.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_workers_end_with_their_parent(tmp_path, sig):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, cwd=Path(__file__).resolve().parent.parent)
    workers = [int(p) for p in parent.stdout.readline().split()]
    assert len(workers) == 2 and all(_alive(p) for p in workers)
    parent.send_signal(sig)
    parent.wait(timeout=20)
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)


def _evaluate(out, *extra):
    return evaluate.main(["dressing", "--scenarios", "dressing-static", "--participants", "1", "--trials", "1",
                          "--estimator", "ground-truth", "--fault", "dropout:at=0", "--out", str(out), *extra])


@pytest.mark.parametrize("extra", [["--trials", "1000000000000"], ["--workers", "1000000000000"],
                                   ["--fault", "glitch"], ["--fault", "jerk:size=5"]])
def test_evaluate_bounds_before_anything_is_written(tmp_path, capsys, extra):
    out = tmp_path / "out"
    assert _evaluate(out, *extra) == 2
    assert not out.exists()
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_collect_bounds_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "data"
    assert collect.main(["--out", str(out), "--iterations", "1000000000000"]) == 2
    assert not out.exists()
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", ["evaluate", "collect"])
def test_an_out_that_is_a_file(tmp_path, capsys, command):
    out = tmp_path / "file"
    out.write_text("keep")
    status = _evaluate(out) if command == "evaluate" else collect.main(["--out", str(out), "--iterations", "1"])
    assert status == 2 and out.read_text() == "keep"
    assert "not a folder" in capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC, errno.EACCES])
def test_an_unwritable_out_is_one_line(tmp_path, capsys, monkeypatch, code):
    def refuse(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(Path, "mkdir", refuse)
    assert _evaluate(tmp_path / "out") == 2
    assert collect.main(["--out", str(tmp_path / "data"), "--iterations", "1"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(os.strerror(code) in line for line in lines)


def test_a_disk_that_fills_up_while_the_results_are_written(tmp_path, capsys, monkeypatch):
    """The first file of the set is written, the second fails: exit 2, one line, and none of this
    run's files (nor a temporary) remain; an older run's set stays as it was."""
    out = tmp_path / "out"
    out.mkdir()
    older = {name: f"older {name}" for name in ("results.json", "trials.json", "results.md")}
    for name, text in older.items():
        (out / name).write_text(text)
    real, calls = fileio._staged, []

    def fill_up(path, write):
        calls.append(path.name)
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(path, write)

    monkeypatch.setattr(fileio, "_staged", fill_up)
    assert _evaluate(out) == 2
    err = capsys.readouterr().err
    last = err.splitlines()[-1]  # after the progress bar
    assert err.count("error") == 1 and last.startswith("python -m capsim.evaluate: error: cannot write the results")
    assert os.strerror(errno.ENOSPC) in last and calls == ["results.json", "trials.json"]
    assert sorted(p.name for p in out.iterdir()) == sorted(older)  # no new file, no temporary
    assert all((out / name).read_text() == text for name, text in older.items())


def test_a_new_set_replaces_an_older_one_whole(tmp_path):
    """A figure of an older run for a scenario not run now goes with the rest of the older set."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "tracking.png").write_text("older")
    (out / "notes.md").write_text("a user's file")
    assert _evaluate(out) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(["notes.md", *(set(evaluation.OUTPUTS) - {
        "tracking.png", "force.png"})])


def test_leftovers_go_and_results_are_byte_identical(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    (a / "recordings").mkdir(parents=True)
    leftovers = [a / ".results.json.k2j3h4.tmp", a / "recordings" / ".x.rrd.abc.partial"]
    for path in leftovers:
        path.write_text("half")
    (a / "notes.tmp").write_text("a user's file")  # not hidden: not ours
    assert _evaluate(a, "--fault", "emi:at=0") == 0
    assert _evaluate(b, "--fault", "emi:at=0") == 0
    assert not any(p.exists() for p in leftovers) and (a / "notes.tmp").exists()
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()
    assert (a / "trials.json").read_bytes() == (b / "trials.json").read_bytes()
    assert "wall" not in (a / "results.json").read_text() and "wall_time_s" in (a / "timings.json").read_text()
    results = __import__("json").loads((a / "results.json").read_text())
    assert results["config"]["fault"] == ["dropout:electrode=1,at=0,size=0", "emi:electrode=all,at=0,size=200,rate=5"]
    assert results["scenarios"]["dressing-static"]["faults_detected"] == 1


def test_results_json_does_not_depend_on_the_workers(tmp_path):
    a, b = tmp_path / "one", tmp_path / "two"
    assert _evaluate(a, "--trials", "2", "--workers", "1") == 0
    assert _evaluate(b, "--trials", "2", "--workers", "2") == 0
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()
    assert (a / "trials.json").read_bytes() == (b / "trials.json").read_bytes()
    assert "workers" not in __import__("json").loads((a / "results.json").read_text())["config"]


def test_remove_temporary_files(tmp_path):
    (tmp_path / "x").mkdir()
    for name in ("x/.a.json.1.tmp", ".b.rrd.2.partial", "c.tmp", ".d.json"):
        (tmp_path / name).write_text("")
    removed = fileio.remove_temporary_files(tmp_path)
    assert sorted(p.name for p in removed) == [".a.json.1.tmp", ".b.rrd.2.partial"]
    assert fileio.remove_temporary_files(tmp_path / "missing") == []
