"""Fit the fast path to the reference solver: `python -m capsim.fastpath_fit`.

1. Solve random limb poses (capsim.sensing.limb_samples) with the reference boundary-element solver,
   in chunks written atomically to a folder (an interrupted run resumes; the same seed gives
   the same poses whatever the number of workers): `capsim.sensing.fastpath.solves`.
2. Fit an ensemble of MLPs on them (`capsim.sensing.fastpath.fitting`) and write
   capsim/data/fastpath_<geometry>.npz.

Regenerates the shipped fast path: `python -m capsim.fastpath_fit --geometry bare --samples 3200
--members 4` and `python -m capsim.fastpath_fit --geometry cloth --samples 3200 --members 2`;
the reference solves take about 45 and 100 minutes of two cores (0.8 s and 3 s of one core per
pose), each member's fit about 4 minutes of one core, the members side by side on the workers.
The validation sets in experiments/data/ come from `--validation --seed 1 --samples 504`. Bad
input, such as a damaged file of solved poses in --data: one line on stderr, exit status 2.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from capsim import resources
from capsim.cli import run_command
from capsim.errors import ConfigurationError
from capsim.sensing import limb_samples
from capsim.sensing.fastpath.fitting import READINGS_WEIGHT, fit
from capsim.sensing.fastpath.solves import generate, load_poses


@dataclass
class FitArgs:
    """Arguments of `python -m capsim.fastpath_fit`."""

    geometry: Literal["bare", "cloth"] = "bare"
    """Which surrogate: the bare (and gown) geometry or the wet cloth's."""
    samples: int = 3200
    """Random poses to solve."""
    members: int = 5
    """Networks in the ensemble."""
    seed: int = 0
    """Seed of the poses and of the members' fits."""
    workers: int = os.cpu_count() or 1
    """Processes for the solves and the members."""
    data: Path | None = None
    """Folder of solved poses (default runs/fastpath_<geometry>)."""
    epochs: int = 300
    """Epochs of each member's fit."""
    readings_weight: float = READINGS_WEIGHT
    """Weight of the loss on the readings through the exact circuit (ReadingsLoss)."""
    out: Path | None = None
    """Surrogate file (default capsim/data/fastpath_<geometry>.npz)."""
    solve_only: bool = False
    """Solve poses, do not fit."""
    validation: bool = False
    """Solve poses from the validation ranges (capsim.sensing.limb_samples.PoseRanges) instead; implies --solve-only."""

    def __post_init__(self) -> None:
        if min(self.samples, self.epochs, self.workers, self.members) < 1:
            raise ConfigurationError("--samples, --epochs, --workers and --members must be positive")
        if not self.readings_weight >= 0:
            raise ConfigurationError("--readings-weight must be zero or positive")


def run(args: FitArgs) -> int:
    """Solve the poses (resuming), then fit and write the surrogate."""
    data = args.data or Path("runs") / f"fastpath_{args.geometry}{'_validation' if args.validation else ''}"
    ranges = limb_samples.PoseRanges() if args.validation else limb_samples.TRAINING_RANGES
    start = time.time()
    generate(data, args.geometry, args.samples, args.seed, ranges, args.workers)
    if args.solve_only or args.validation:
        return 0
    surrogate = fit(load_poses(data), args.epochs, args.seed, members=args.members, workers=args.workers,
                    readings_weight=args.readings_weight)
    out = args.out or resources.fastpath_file(args.geometry)
    surrogate.save(out)
    print(f"wrote {out} ({time.time() - start:.0f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m capsim.fastpath_fit`: flags from `FitArgs` (exit status 2 and one error line on bad input)."""
    return run_command(FitArgs, run, argv, prog="python -m capsim.fastpath_fit", description=__doc__.splitlines()[0],
                       errors=(ValueError, OSError))


if __name__ == "__main__":
    sys.exit(main())
