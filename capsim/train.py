"""Train the paper's estimator on an Algorithm 1 dataset: `python -m capsim.train --data DIR --out FILE`.

Adam (lr 0.001, betas 0.9 and 0.999), batch 128, 100 epochs, MSE on standardised labels, a
validation split of whole trajectories, and the height baseline fitted on the same training
windows (`capsim.learning.training`). The state is saved after every epoch; the same command
resumes an interrupted run (Ctrl-C or SIGTERM). --augment-offset and --augment-noise (off by
default, beyond the paper) add drift-like offsets and noise to the training windows.

Writes the checkpoint and, beside it (or into --report DIR), `<stem>_report.json`,
`<stem>_report.md` and `<stem>_loss.png`, all or none: MAE and RMSE per output (cm, degrees) of
the estimator, the baseline (p_z only) and the training mean, on the validation split and on
every --eval-data set (collected the same way from other people). Bad input or a refused write
(a full disk): one line on stderr, exit status 2.
"""

from __future__ import annotations

import math
import signal
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal

import torch

from capsim.cli import run_command
from capsim.errors import ConfigurationError
from capsim.learning.training import VALIDATION, Recipe, progress_path, run_training

__all__ = ["TrainArgs", "main"]

PROG = "python -m capsim.train"


@dataclass
class TrainArgs:
    """Arguments of `python -m capsim.train`."""

    data: Path
    """Dataset folder written by `python -m capsim.collect`."""
    out: Path
    """Checkpoint file to write (weights, configuration, normalisation, baseline)."""
    epochs: int = 100
    """Passes over the training split."""
    seed: int = 0
    """Seed of the validation split, the initial weights and the batch order."""
    batch_size: int = 128
    """Windows per optimisation step."""
    lr: float = 1e-3
    """Adam learning rate (betas 0.9, 0.999)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """cpu, or cuda (used only when asked for; an error where there is none)."""
    threads: int = 1
    """CPU threads of torch. At batch 128 the layers are too small to gain much from more, and on a
    machine shared with other jobs more threads are far slower (experiments/bench_train.py)."""
    val_fraction: float = 0.1
    """Fraction of the trajectories held out for validation."""
    augment_offset: float = 0.0
    """Beyond the paper (0 = off): standard deviation (counts) of a random constant added to each
    electrode over each training window, drawn afresh every batch, as a baseline drift would."""
    augment_noise: float = 0.0
    """Beyond the paper (0 = off): standard deviation (counts) of fresh white noise added to each
    training reading every batch."""
    eval_data: tuple[Path, ...] = ()
    """More dataset folders to report errors on (other people, same procedure and sensor)."""
    report: Path | None = None
    """Folder for the report files (default: the checkpoint's folder)."""

    def __post_init__(self) -> None:
        self.eval_data = tuple(Path(p) for p in self.eval_data)
        for name in ("epochs", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise ValueError(f"--seed must be non-negative, got {self.seed}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"--lr must be positive, got {self.lr}")
        for name in ("augment_offset", "augment_noise"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"--{name.replace('_', '-')} must be a non-negative number, got {getattr(self, name)}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"--val-fraction must lie in (0, 1), got {self.val_fraction}")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"--device must be cpu or cuda, got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("--device cuda was asked for, but no CUDA device is available")

    def recipe(self) -> Recipe:
        """The flags that decide the trained weights (with the data)."""
        return Recipe(**{f.name: getattr(self, f.name) for f in fields(Recipe)})


def _report(args: TrainArgs) -> int:
    try:
        report = run_training(args.data, args.out, args.recipe(), args.eval_data, args.report, args.device,
                              args.threads)
    except OSError as error:
        if isinstance(error, FileNotFoundError) or error.filename is None:
            raise
        kept = "; the state of the last finished epoch is kept: run the same command again to resume" \
            if progress_path(args.out).is_file() else ""
        raise ConfigurationError(f"cannot write {error.filename}: {error.strerror}{kept}") from None
    result = report["evaluations"][VALIDATION]["estimator"]["mae"]
    print(f"wrote {args.out}; validation MAE " + ", ".join(f"{k} {v:.2f}" for k, v in result.items()))
    return 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt  # so that SIGTERM, like Ctrl-C, removes the temporary files on its way out


def main(argv: list[str] | None = None) -> int:
    """`python -m capsim.train`: flags from `TrainArgs` (exit status 2 and one error line on bad input,
    130 when interrupted)."""
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return run_command(TrainArgs, _report, argv, prog=PROG, description=__doc__.splitlines()[0],
                           errors=(ValueError, OSError))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
