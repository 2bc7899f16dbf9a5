"""Benchmarks: `python -m capsim.bench capacitance [--quick] [--out DIR]`.

capacitance: the reference solver against exact results, its convergence on the
sensor-over-limb scene, the fast path against the reference on the stored validation poses
(both modes), and throughput and latency of both paths (`capsim.sensing.benchmark`). Prints a
Markdown report and writes it with the numbers as JSON, both or neither. Bad input or a refused
write: one line on stderr, exit status 2.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from capsim import fileio
from capsim.cli import run_command
from capsim.sensing import benchmark as benchmarks

__all__ = ["BenchArgs", "main"]


@dataclass
class BenchArgs:
    """Arguments of `python -m capsim.bench`."""

    benchmark: Literal["capacitance"]
    """Which benchmark: capacitance (reference and fast-path accuracy and speed)."""
    quick: bool = False
    """Skip the finest convergence level."""
    out: Path | None = None
    """Output folder (default experiments/results, or runs/bench with --quick)."""

    def __post_init__(self) -> None:
        if self.out is None:
            self.out = Path("runs") / "bench" if self.quick else Path("experiments") / "results"


def capacitance(args: BenchArgs) -> int:
    """Run the capacitance benchmark, print its report and write it with the numbers."""
    results = benchmarks.capacitance(args.quick)
    text = benchmarks.markdown(results)
    print(text)
    fileio.atomic_write_set({args.out / "bench_capacitance.json": fileio.json_text(results),
                             args.out / "bench_capacitance.md": text})
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m capsim.bench`: flags from `BenchArgs` (exit status 2 and one error line on bad input)."""
    return run_command(BenchArgs, capacitance, argv, prog="python -m capsim.bench",
                       description=__doc__.splitlines()[0], positional=("benchmark",), errors=(ValueError, OSError))


if __name__ == "__main__":
    sys.exit(main())
