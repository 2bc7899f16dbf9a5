"""A grid of evaluate runs on Ray: `python -m capsim.sweep SPEC.toml --out DIR [--address ADDRESS]`.

`capsim.study.sweeps` holds the spec format (a task, a [fixed] table of evaluate options and a
[grid] table of lists), how cells run and resume, and the outputs in DIR (cells/, sweep.json,
sweep.md, sweep_AXIS.png). Bad input (the spec, a cell evaluate would refuse, a flag, a missing
Ray) prints one line on stderr and exits with status 2 before Ray starts or anything is written;
the command exits 1 when a cell failed.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from capsim.cli import run_command
from capsim.study.sweeps import SpecError, sweep

__all__ = ["Args", "main"]

PROG = "python -m capsim.sweep"


@dataclass(frozen=True)
class Args:
    """The command's arguments."""

    spec: Path
    """The sweep spec (TOML, `capsim.study.sweeps`' format)."""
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


def _run(args: Args) -> int:
    summary = sweep(args.spec, args.out, address=args.address, num_cpus=args.num_cpus)
    print(f"{len(summary['cells'])} cell(s) done ({summary['skipped']} skipped, {summary['ran']} run), "
          f"{len(summary['failed'])} failed: {args.out / 'sweep.json'}")
    return 1 if summary["failed"] else 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (1 when a cell failed)."""
    try:
        return run_command(Args, _run, argv, prog=PROG, positional=("spec",),
                           description="Run a grid of capsim.evaluate configurations as Ray tasks (capsim.study.sweeps: "
                           "the spec format); resumable, aggregated into OUT/sweep.json, sweep.md and sweep_AXIS.png.")
    except SystemExit as stop:  # a malformed command line (one line on stderr already) or --help
        return int(stop.code or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted (finished cells are kept; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
