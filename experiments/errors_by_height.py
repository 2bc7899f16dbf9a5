"""Where the estimator sees the pose: its errors on held-out windows by the sensor's height p_z.

The limb adds ~14 counts per electrode at 1 cm, ~2 at 5 cm and ~0.5 at 15 cm, so each output is
observable only up to some height. This evaluates a checkpoint on the validation split of its
training data (the same split by trajectory as `python -m capsim.train`) and on other datasets,
per height band, beside the error of predicting the training mean.

    python experiments/errors_by_height.py --model assets/estimator_gown.pt --data DIR [--eval-data DIR ...]
        [--out experiments/results/errors_by_height_gown]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from capsim import fileio
from capsim.learning import dataset
from capsim.learning.network import load_estimator
from capsim.learning.training import VALIDATION, errors, split_by_trajectory

BANDS_CM = ((0, 2), (2, 5), (5, 8), (8, 15.01))


def band_errors(predicted: np.ndarray, labels: np.ndarray, mean: np.ndarray) -> list[dict]:
    """MAE per output of the estimator and of the training mean, per p_z band."""
    rows = []
    for low, high in BANDS_CM:
        inside = (labels[:, 1] >= low / 100) & (labels[:, 1] < high / 100)
        row = {"band_cm": [low, min(high, 15)], "windows": int(inside.sum())}
        row.update(errors(predicted[inside], labels[inside])["mae"])
        mean_mae = errors(np.broadcast_to(mean, labels[inside].shape), labels[inside])["mae"]
        row.update({f"{key}_mean": value for key, value in mean_mae.items()})
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True, help="the model's training dataset")
    parser.add_argument("--eval-data", type=Path, nargs="*", default=[])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    estimator = load_estimator(args.model)
    info = estimator.info or {}
    data = dataset.load(args.data)
    _, val = split_by_trajectory(data.trajectory, info.get("val_fraction", 0.1), info.get("seed", 0))
    sets = {VALIDATION: (data, val)}
    sets.update({Path(p).name: (dataset.load(p), None) for p in args.eval_data})
    mean = estimator.normalisation.label_mean
    report = {"model": args.model.name, "data": args.data.name, "sets": {}}
    for name, (ds, indices) in sets.items():
        windows = ds.windows if indices is None else ds.windows.subset(indices)
        labels = ds.labels if indices is None else ds.labels[indices]
        predicted = np.concatenate([estimator.predict(windows[i:i + 8192]) for i in range(0, len(windows), 8192)])
        report["sets"][name] = band_errors(predicted, labels, mean)
    first = report["sets"][VALIDATION][0]
    keys = [k for k in first if k not in ("band_cm", "windows") and not k.endswith("_mean")]
    lines = [f"# Estimator errors by height: `{args.model.name}`", "",
             "MAE of the estimator (the training mean's in brackets) per band of the true p_z.", "",
             "| data | p_z cm | windows | " + " | ".join(f"MAE {k.replace('_cm', ' cm').replace('_deg', ' deg')}"
                                                         for k in keys) + " |",
             "|---|---|---:|" + "---:|" * len(keys)]
    for name, rows in report["sets"].items():
        for row in rows:
            cells = " | ".join(f"{row[k]:.2f} ({row[k + '_mean']:.2f})" for k in keys)
            lines.append(f"| {name} | {row['band_cm'][0]:g}-{row['band_cm'][1]:g} | {row['windows']} | {cells} |")
    text = "\n".join(lines) + "\n"
    if args.out is not None:
        fileio.atomic_write_json(args.out.with_suffix(".json"), report)
        fileio.atomic_write_text(args.out.with_suffix(".md"), text)
    print(text)


if __name__ == "__main__":
    main()
