"""What the sweep reports (`dressing_sweeps.py`, `bathing_sweeps.py`) share: their command line,
reading the sweeps' sweep.json and writing NAME.png, NAME.json and NAME.md atomically."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from pathlib import Path

from capsim import fileio


def arguments(description: str, argv: list[str] | None) -> argparse.Namespace:
    """--sweeps (folder of the sweep outputs) and --out (where the report goes)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--sweeps", type=Path, default=Path("runs/sweeps"), help="folder of the sweep outputs")
    parser.add_argument("--out", type=Path, default=Path("experiments/results"))
    return parser.parse_args(argv)


def load_sweeps(folder: Path, names: Iterable[str]) -> dict[str, dict]:
    """The sweep.json of each named sweep under `folder`; one that has not been run is left out
    (and named on stderr)."""
    sweeps = {}
    for name in names:
        path = folder / name / "sweep.json"
        if path.exists():
            sweeps[name] = json.loads(path.read_text())
        else:
            print(f"{name}: not run ({path} missing)", file=sys.stderr)
    return sweeps


def write_report(out: Path, stem: str, figure, report: dict, md: list[str]) -> None:
    """OUT/STEM.png (the figure, then closed), OUT/STEM.json and OUT/STEM.md, each atomically; prints the Markdown."""
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fileio.atomic_write_with(out / f"{stem}.png", lambda handle: figure.savefig(handle, format="png", dpi=110))
    plt.close(figure)
    fileio.atomic_write_json(out / f"{stem}.json", report)
    fileio.atomic_write_text(out / f"{stem}.md", "\n".join(md) + "\n")
    print("\n".join(md))
