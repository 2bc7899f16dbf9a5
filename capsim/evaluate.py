"""Algorithm 2 closed loop, the paper's trials: `python -m capsim.evaluate dressing|bathing`.

Scenarios (`capsim.loop.trial.SCENARIOS`), each run for participants x seeded trials (the paper:
4 x 2 = 8): `dressing` runs dressing-static, -vertical and -lateral, `bathing` bathing-leg and
-arm. `capsim.loop.trial` defines them, the success rules and the metrics. A scenario averages its
trials (a trial counts once; std_distance_cm pools every sample).

World parameters (`capsim.loop.task.World`, each default sourced where it is defined):
--motion-period (the arm motion's speed), --drift-pin and --drift-gain (the readout's drifts),
--sleeve-radius (the gown's opening) and --loop-off NAME (an ablation of the loop's additions to
the paper's law: anti_windup, rate_filter, limit_to_range).

Estimators (--estimator): model (the trained network, --model), baseline (the single-electrode
height model stored in the same checkpoint: p_y = theta = 0), ground-truth (the scene's label)
and open-loop (no sensing: a straight line). --baselines adds baseline and open-loop to the
same table.

Faults (--fault NAME[:key=value,...], repeatable; `capsim.loop.faults`): dropout, stuck, saturate,
emi, drift-step (sensor faults on the counts) and jerk (a sudden limb motion), injected into every
trial; the sensor-fault monitor (`capsim.loop.monitor`) always runs, and each scenario reports
faults_detected (trials in which it flagged a fault), detection_latency_s and peak_force_n.

Outputs in --out: results.json ({"scenarios": {NAME: {"trials", "successes", ...}}, and
"baselines": {ESTIMATOR: {"scenarios": ...}} with --baselines; byte-identical for the same
command and seed, whatever --workers), timings.json (wall times), trials.json (every trial),
results.md (the table beside the paper's numbers), distance.png, tracking.png, force.png, and
with --record one rerun recording per trial in recordings/ (`rerun FILE.rrd` opens one). All but
the recordings are written as a set: on an error while writing them none of this run's remain,
and an older run's set in --out stays as it was (`capsim.fileio.atomic_write_set`).

Bad input (unknown task or scenario, a missing model or fast path, a model for another window
size or sensor cover, a bad --fault, --trials over 1000, an --out that is a file or cannot be
written, a full disk) prints one line on stderr and exits with status 2, before anything is
written where it can be checked first. Temporary files an interrupted run left in --out are
removed by the next. Worker processes (--workers) end with the command (`capsim.processes`).
"""
from __future__ import annotations

import os

if __name__ == "__main__":  # before numpy loads: BLAS threads only slow down a trial's small matrices
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys
from collections.abc import Sequence

from capsim.cli import run_command
from capsim.study.evaluation import DESCRIPTION, PROG, Args, evaluate, one_thread
from capsim.study.report import report

__all__ = ["main"]


def _run(args: Args) -> int:
    one_thread()
    print(report(evaluate(args)))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status."""
    try:
        return run_command(Args, _run, argv, prog=PROG, description=DESCRIPTION, positional=("task",))
    except SystemExit as stop:  # a malformed command line (one line on stderr already) or --help
        return int(stop.code or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
