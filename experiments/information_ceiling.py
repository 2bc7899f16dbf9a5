"""The information ceiling: the Cramér-Rao bound per output and height band, beside the estimator.

For a straight limb (radius 3.75 cm by default) at poses drawn over S (p_y in [-10, 10] cm,
theta_y and theta_z in [-pi/8, pi/8]) in bands of the height p_z, this computes the fast path's
Jacobian of the mean counts and the bound `capsim.sensing.ceiling.crb` of one 50-sample window under the
readout model: white noise (with rounding) only, plus the per-pin drift, plus the common gain
drift, all; under the current readout defaults and under the earlier one (0.5-count per-pin
drift, no gain drift). Poses whose plate comes within 6 mm of the limb are redrawn (the
collection keeps 5 mm, the fast path was fitted down to 4 mm), which thins out tilted poses in
the lowest band. Beside the bounds: the trained estimators' MAE per band
(experiments/results/errors_by_height_*.json) and the spread of predicting the training mean.

    python experiments/information_ceiling.py [--out experiments/results] [--poses-per-band 60] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from capsim import fileio, geometry
from capsim.sensing import ceiling
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor
from capsim.world import human

TASK_COVERS = ("gown", "wet_cloth")
"""The covers of the paper's two tasks (dressing, bathing)."""
BANDS_CM = ((0, 2), (2, 4), (4, 6), (6, 8), (8, 10), (10, 15))
ERROR_BANDS_CM = ((0, 2), (2, 5), (5, 8), (8, 15))
"""The bands of experiments/errors_by_height.py, for the side-by-side table."""
S_LOW = np.array([-0.10, 0.0, -math.pi / 8, -math.pi / 8])
S_HIGH = np.array([0.10, 0.15, math.pi / 8, math.pi / 8])
MIN_CLEARANCE = 0.006
"""Smallest plate-to-limb clearance of a pose [m], steps of the differences included."""
TO_REPORT = np.array([100.0, 100.0, 180 / math.pi, 180 / math.pi])
"""SI -> (cm, cm, deg, deg)."""
UNITS = ("cm", "cm", "deg", "deg")
KEYS = tuple(f"{o}_{u}" for o, u in zip(ceiling.OUTPUTS, UNITS))
CENTRED = 0.03
"""|p_y| [m] of the poses in the 'centred' statistic: the limb under the plate (8.5 cm wide)."""
STABLE = 0.1
"""Largest relative change of any output's bound when the difference steps are halved for a pose
to count as having a Jacobian; others (the wet cloth touching the skin) are counted, not used."""
MAE_PER_SIGMA = math.sqrt(2 / math.pi)
"""MAE / standard deviation of a Gaussian (0.798)."""
NEW, OLD = ReadoutConfig(), ReadoutConfig(drift_std_counts=0.5, gain_drift_std=0.0)
ISSUE = ReadoutConfig(noise_std_counts=(0.5,) * 6, drift_std_counts=0.5, gain_drift_std=0.0)
"""The issue's check: 0.5-count white noise on every pin, 0.5-count drift."""
PRIOR_STD = (S_HIGH - S_LOW) / math.sqrt(12)
"""Standard deviation of y uniform over S [m, m, rad, rad], the spread of the prior variants."""
VARIANTS = {  # name: (readout, window_covariance flags, with the prior)
    "white": (NEW, {"pin_drift": False, "gain_drift": False}, False),
    "white+pin": (NEW, {"gain_drift": False}, False),
    "white+gain": (NEW, {"pin_drift": False}, False),
    "all": (NEW, {}, False),
    "old_all": (OLD, {}, False),
    "all_prior": (NEW, {}, True),
    "old_all_prior": (OLD, {}, True),
}
VARIANT_LABELS = {
    "white": "white noise + rounding",
    "white+pin": "+ pin drift 0.1 count",
    "white+gain": "+ gain drift 1e-3",
    "all": "all (current defaults)",
    "old_all": "old: pin drift 0.5 count",
    "all_prior": "all, with the prior of S",
    "old_all_prior": "old, with the prior of S",
}


def sample_band(rng: np.random.Generator, band_cm: tuple[float, float], n: int, radius: float) -> tuple[np.ndarray, float]:
    """n poses (n, 4) uniform over S with p_z in the band, redrawn below MIN_CLEARANCE; and the
    fraction of draws accepted."""
    accepted, drawn = [], 0
    while sum(len(a) for a in accepted) < n:
        y = rng.uniform(S_LOW, S_HIGH, (4 * n, 4))
        y[:, 1] = rng.uniform(band_cm[0] / 100, band_cm[1] / 100, 4 * n)
        drawn += len(y)
        accepted.append(y[ceiling.limb_clearance(y, radius) >= MIN_CLEARANCE])
        if drawn > 400 * n:
            raise RuntimeError(f"band {band_cm} cm: too few poses clear the plate")
    y = np.concatenate(accepted)
    return y[:n], sum(len(a) for a in accepted) / drawn


def check_labels(y: np.ndarray, radius: float) -> None:
    """Every pose's construction round-trips through human.sensor_label."""
    limb = ceiling.limb_frame_capsule(radius)
    for yi in y:
        label = human.sensor_label(geometry.label_pose(yi), limb)
        assert np.allclose(label, yi, atol=1e-9), (yi, label)


def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    """The q-quantile of values under weights (the smallest value whose cumulative weight reaches q)."""
    order = np.argsort(values)
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, q * cum[-1])])


def finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summarise(bounds: np.ndarray, y: np.ndarray, weights: np.ndarray, stable: np.ndarray, bands) -> list[dict]:
    """Median and 90th percentile of the bound (poses, 4) per output, in cm / deg, per band, over
    the poses whose Jacobian is stable; and the median over those of them with |p_y| <= 3 cm."""
    rows = []
    for low, high in bands:
        band = (y[:, 1] >= low / 100) & (y[:, 1] < high / 100 + 1e-12)
        inside, centred = band & stable, band & stable & (np.abs(y[:, 0]) <= CENTRED)
        row = {"band_cm": [low, high], "poses": int(inside.sum()), "unstable_poses": int((band & ~stable).sum()),
               "centred_poses": int(centred.sum())}
        for k, key in enumerate(KEYS):
            values = bounds[:, k] * TO_REPORT[k]
            row[key] = {"mean": finite(float(np.sum(values[inside] * weights[inside]) / np.sum(weights[inside]))),
                        "median": finite(weighted_quantile(values[inside], weights[inside], 0.5)),
                        "p90": finite(weighted_quantile(values[inside], weights[inside], 0.9)),
                        **({"median_centred": finite(weighted_quantile(values[centred], weights[centred], 0.5))}
                           if centred.any() else {})}
        rows.append(row)
    return rows


def cover_bounds(cover: str, args, rng: np.random.Generator, bar: tqdm) -> dict:
    """Bounds per pose and variant for one cover, their band summaries and the step check."""
    sensor = Sensor(cover=cover)
    f = ceiling.limb_readings(sensor, args.radius)
    poses, weights, acceptance = [], [], {}
    for band in BANDS_CM:
        y, accepted = sample_band(rng, band, args.poses_per_band, args.radius)
        check_labels(y, args.radius)
        poses.append(y)
        weights.append(np.full(len(y), (band[1] - band[0]) / len(y)))  # uniform density in p_z
        acceptance[f"{band[0]}-{band[1]}"] = accepted
    y, w = np.concatenate(poses), np.concatenate(weights)
    jac, m, jac_half = [], [], []
    for start in range(0, len(y), args.chunk):
        j, mm = ceiling.jacobian(f, y[start:start + args.chunk], ceiling.DEFAULT_STEPS)
        jh, _ = ceiling.jacobian(f, y[start:start + args.chunk], ceiling.DEFAULT_STEPS / 2)
        jac.append(j), m.append(mm), jac_half.append(jh)
        bar.update(len(j))
    jac, m, jac_half = np.concatenate(jac), np.concatenate(m), np.concatenate(jac_half)
    bounds = {name: ceiling.crb(jac, ceiling.window_covariance(m, readout, args.window, **flags),
                                PRIOR_STD if prior else None)
              for name, (readout, flags, prior) in VARIANTS.items()}
    half = ceiling.crb(jac_half, ceiling.window_covariance(m, NEW, args.window))
    with np.errstate(invalid="ignore"):
        change = np.nan_to_num(np.abs(half / bounds["all"] - 1), nan=0.0)
    stable = change.max(axis=1) <= STABLE
    return {
        "poses": y, "bounds": bounds,
        "summary": {name: summarise(b, y, w, stable, BANDS_CM) for name, b in bounds.items()},
        "summary_error_bands": {name: summarise(b, y, w, stable, ERROR_BANDS_CM) for name, b in bounds.items()},
        "acceptance": acceptance,
        "step_check": {"steps": ceiling.DEFAULT_STEPS.tolist(), "stable_threshold": STABLE,
                       "unstable_poses": int((~stable).sum()),
                       "unstable_min_clearance_mm": [float(1000 * c) for c in
                                                     np.sort(ceiling.limb_clearance(y[~stable], args.radius))],
                       "median_rel_change_at_half_step": dict(zip(KEYS, np.median(change[stable], axis=0).tolist())),
                       "p99_rel_change_at_half_step": dict(zip(KEYS, np.quantile(change[stable], 0.99, axis=0).tolist()))},
        "mean_counts_range": [float(m.min()), float(m.max())],
    }


def sanity(radii) -> dict:
    """The issue's check: a centred limb 5 cm below, bounds under the issue's and today's readout."""
    y = np.array([0.0, 0.05, 0.0, 0.0])
    cases = {
        "issue_white_0.5": (ISSUE, {"pin_drift": False, "gain_drift": False, "rounding": False}),
        "issue_pin_drift_0.5": (ISSUE, {"gain_drift": False, "rounding": False}),
        "old_defaults_pin_drift_0.5": (OLD, {}),
        "new_white": (NEW, {"pin_drift": False, "gain_drift": False}),
        "new_white+pin": (NEW, {"gain_drift": False}),
        "new_white+gain": (NEW, {"pin_drift": False}),
        "new_all": (NEW, {}),
    }
    out = {}
    for cover in TASK_COVERS:
        for radius in radii:
            jac, m = ceiling.jacobian(ceiling.limb_readings(Sensor(cover=cover), radius), y)
            rows = {name: dict(zip(KEYS, (ceiling.crb(jac, ceiling.window_covariance(m, r, **flags)) * TO_REPORT).tolist()))
                    for name, (r, flags) in cases.items()}
            # The issue's "drift common to the pins": 0.5 count added to every pin alike.
            common = ceiling.window_covariance(m, ISSUE, pin_drift=False, gain_drift=False, rounding=False) + 0.25
            rows["issue_common_offset_0.5"] = dict(zip(KEYS, (ceiling.crb(jac, common) * TO_REPORT).tolist()))
            out[f"{cover}_r{radius * 100:g}cm"] = rows
    return out


def model_errors(results: Path, cover: str) -> list[dict] | None:
    path = results / f"errors_by_height_{cover}.json"
    if not path.exists():
        return None
    import json
    return json.loads(path.read_text())["sets"]["validation"]


def prior_spread() -> dict:
    """Standard deviation and MAE of predicting the centre of S for poses uniform over S."""
    width = (S_HIGH - S_LOW) * TO_REPORT
    return {key: {"std": float(wd / math.sqrt(12)), "mae": float(wd / 4)} for key, wd in zip(KEYS, width)}


def fmt(x) -> str:
    return "inf" if x is None else f"{x:.2f}" if x < 100 else f"{x:.0f}"


def markdown(report: dict) -> str:
    out = ["# Information ceiling: the Cramér-Rao bound per output and height band", "",
           (f"Straight limb of radius {report['radius_m'] * 100:g} cm under the fast path (floating readings, strays "
           f"included); one window of {report['window']} samples at a static pose; {report['poses_per_band']} poses "
           f"per band, uniform over S (p_y in [-10, 10] cm, angles in [-22.5, 22.5] deg), redrawn where the plate "
           f"comes within {MIN_CLEARANCE * 1000:g} mm of the limb. The bound is on the standard deviation of any "
           "unbiased estimator from that window; median over the band's poses (90th percentile in brackets)."), "",
           ("Readout (`capsim.sensing.readout.ReadoutConfig`): white noise 0.2-1.0 count per pin plus rounding (1/12 count^2 "
           "per sample); current defaults add a per-pin drift of 0.1 count and a common gain drift of 1e-3 of each "
           "reading, constant over the window; the earlier default had a 0.5-count per-pin drift and no gain drift."), ""]
    s = report["sanity"]
    out += ["## Sanity check (issue 11): centred limb, 5 cm below, theta_z bound", "",
            ("| cover, radius | 0.5-count white | + 0.5-count pin drift | + 0.5-count common offset | old defaults | "
            "current: white | + pin | + gain | all |"), "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, rows in s.items():
        cells = [rows[c]["theta_z_deg"] for c in ("issue_white_0.5", "issue_pin_drift_0.5", "issue_common_offset_0.5",
                                                  "old_defaults_pin_drift_0.5", "new_white", "new_white+pin",
                                                  "new_white+gain", "new_all")]
        out.append(f"| {name} | " + " | ".join(f"{c:.2f}" for c in cells) + " deg |")
    out += ["", "Same pose, all four outputs (cm, cm, deg, deg):", "",
            "| cover, radius | readout | " + " | ".join(KEYS) + " |", "|---|---|" + "---:|" * 4]
    for name, rows in s.items():
        for case in ("issue_white_0.5", "issue_pin_drift_0.5", "new_white", "new_all"):
            out.append(f"| {name} | {case} | " + " | ".join(f"{rows[case][k]:.2f}" for k in KEYS) + " |")
    for cover, c in report["covers"].items():
        out += ["", f"## {cover}: bound per band", "",
                "Median (90th percentile) [median with |p_y| <= 3 cm] of the bound on the standard deviation.", "",
                "| p_z cm | poses | readout | " + " | ".join(f"{k.replace('_cm', ' cm').replace('_deg', ' deg')}"
                                                         for k in KEYS) + " |", "|---|---|---|" + "---:|" * 4]
        for b, band in enumerate(BANDS_CM):
            for name in VARIANTS:
                row = c["summary"][name][b]
                cells = " | ".join(f"{fmt(row[k]['median'])} ({fmt(row[k]['p90'])}) [{fmt(row[k]['median_centred']) if 'median_centred' in row[k] else '-'}]"
                                   for k in KEYS)
                poses = f"{row['poses']} ({row['centred_poses']})"
                out.append(f"| {band[0]}-{band[1]} | {poses} | {VARIANT_LABELS[name]} | {cells} |")
        out += ["", "Pose acceptance (plate clearance) per band: "
                + ", ".join(f"{k} cm {v:.0%}" for k, v in c["acceptance"].items())
                + f". Step check: {c['step_check']['unstable_poses']} poses whose bound moves by more than "
                f"{STABLE:.0%} when the difference steps are halved are left out of the statistics (plate clearance "
                + ", ".join(f"{v:.1f}" for v in c["step_check"]["unstable_min_clearance_mm"]) + " mm); over the "
                "others halving the steps changes the bound by a median "
                + ", ".join(f"{v:.1%}" for v in c["step_check"]["median_rel_change_at_half_step"].values())
                + " (99th percentile " + ", ".join(f"{v:.1%}" for v in c["step_check"]["p99_rel_change_at_half_step"].values())
                + ") for (p_y, p_z, theta_y, theta_z)."]
    prior = report["prior_spread"]
    out += ["", "## Beside the estimator", "",
            "The model's MAE on its validation split (experiments/results/errors_by_height_*.json, the bands of "
            "experiments/errors_by_height.py) beside the bounds scaled to an MAE: for a Gaussian error MAE = "
            f"{MAE_PER_SIGMA:.2f} sigma, so 0.80 x bound is the MAE of an efficient estimator. Two bounds: the "
            "unbiased one (median over the band), which an estimator that leans on the training distribution "
            "can beat wherever the window alone says little; and the one with a Gaussian prior of S's spread "
            "(F + diag(std_S^-2) per pose; mean over the band, as the MAE is a mean), the fairer ceiling for a "
            "trained network, which has learnt that prior; it is an approximation rather than a strict bound "
            "(the prior over S is uniform, not Gaussian, and the validation windows are not spread uniformly "
            "over S). The gown estimator was trained under the current readout model (its 'all' column is the "
            "like-for-like one); the wet-cloth estimator under the previous one (0.5 count of independent pin "
            "drift, no gain drift: its 'old' column). 'mean MAE' is the MAE of predicting the training mean on the "
            "same windows. Spread of S (uniform, std / MAE about the centre): "
            + ", ".join(f"{k} {v['std']:.1f} / {v['mae']:.1f}" for k, v in prior.items()) + ".", ""]
    for cover, c in report["covers"].items():
        errs = report["model_mae"].get(cover)
        out += [f"### {cover}", "", ("| p_z cm | output | 0.80 x median bound, current | 0.80 x median bound, old | "
                "0.80 x mean prior bound, current | 0.80 x mean prior bound, old | model MAE | mean MAE |"),
                "|---|---|---:|---:|---:|---:|---:|---:|"]
        for b, band in enumerate(ERROR_BANDS_CM):
            for k in KEYS:
                cells = []
                for name, stat in (("all", "median"), ("old_all", "median"), ("all_prior", "mean"),
                                   ("old_all_prior", "mean")):
                    value = c["summary_error_bands"][name][b][k][stat]
                    cells.append(fmt(None if value is None else MAE_PER_SIGMA * value))
                tail = "- | -" if errs is None else f"{errs[b][k]:.2f} | {errs[b][k + '_mean']:.2f}"
                out.append(f"| {band[0]}-{band[1]} | {k} | " + " | ".join(cells) + f" | {tail} |")
        out.append("")
    out += [("Caveats: the bound is local (the Jacobian at the pose) and for unbiased estimators; it uses the "
            "fast path's readings, not the reference solver's; one straight limb of one radius; a static pose "
            "(the collection's windows move at 3-10 cm/s, so their last-sample label is not a static pose); "
            "drifts treated as Gaussian nuisances of their stationary spread, as for an estimator that sees one "
            "window. The rounding term assumes the noise dithers the rounding, which the quietest pin (0.2 "
            "count) only partly does."), ""]
    return "\n".join(out)


def plot(report: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    covers = list(report["covers"])
    fig, axes = plt.subplots(len(covers), 4, figsize=(16, 3.6 * len(covers)), squeeze=False)
    centres = [(a + b) / 2 for a, b in BANDS_CM]
    styles = {"white": ("C0", "-"), "white+pin": ("C1", "-"), "white+gain": ("C2", "-"), "all": ("k", "-"),
              "old_all": ("C3", "--"), "all_prior": ("k", ":")}
    for r, cover in enumerate(covers):
        c, errs = report["covers"][cover], report["model_mae"].get(cover)
        for k, key in enumerate(KEYS):
            ax = axes[r][k]
            for name, (color, ls) in styles.items():
                med = [np.nan if row[key]["median"] is None else row[key]["median"] for row in c["summary"][name]]
                ax.plot(centres, med, color=color, ls=ls, marker=".", label=f"bound: {VARIANT_LABELS[name]}")
            if errs is not None:
                ax.plot([(a + b) / 2 for a, b in ERROR_BANDS_CM], [row[key] for row in errs], "D", mfc="none",
                        color="m", label="model MAE (validation)")
                ax.plot([(a + b) / 2 for a, b in ERROR_BANDS_CM], [row[key + "_mean"] for row in errs], "x",
                        color="0.5", label="training-mean MAE")
            ax.axhline(report["prior_spread"][key]["std"], color="0.7", lw=0.8, ls=":", label="std of S")
            ax.set_yscale("log")
            ax.set_xlabel("p_z band centre [cm]")
            ax.set_title(f"{cover}: {key.replace('_', ' ')}")
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Cramér-Rao bound (median std over the band, one 50-sample window) vs the estimator's MAE "
                 "(MAE = 0.80 std for a Gaussian)")
    fig.tight_layout()
    fileio.atomic_write_with(path, lambda h: fig.savefig(h, format="png", dpi=110))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/results"), help="output folder")
    parser.add_argument("--poses-per-band", type=int, default=60, help="poses drawn per height band and cover")
    parser.add_argument("--radius", type=float, default=0.0375, help="limb radius [m]")
    parser.add_argument("--sanity-radii", type=float, nargs="+", default=[0.025, 0.0375, 0.05],
                        help="radii [m] of the centred-limb check")
    parser.add_argument("--window", type=int, default=50, help="samples per window")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chunk", type=int, default=64, help="poses per fast-path batch")
    parser.add_argument("--covers", nargs="+", default=list(TASK_COVERS), choices=TASK_COVERS)
    args = parser.parse_args()
    start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    report = {"radius_m": args.radius, "window": args.window, "poses_per_band": args.poses_per_band,
              "seed": args.seed, "bands_cm": [list(b) for b in BANDS_CM], "outputs": list(KEYS),
              "readouts": {"current": {"noise_std_counts": NEW.noise_std_counts, "drift_std_counts": NEW.drift_std_counts,
                                       "gain_drift_std": NEW.gain_drift_std},
                           "old": {"noise_std_counts": OLD.noise_std_counts, "drift_std_counts": OLD.drift_std_counts,
                                   "gain_drift_std": OLD.gain_drift_std}},
              "variants": VARIANT_LABELS, "prior_spread": prior_spread(), "covers": {}, "model_mae": {}}
    report["sanity"] = sanity(args.sanity_radii)
    with tqdm(total=len(args.covers) * len(BANDS_CM) * args.poses_per_band, desc="poses", unit="pose") as bar:
        for cover in args.covers:
            c = cover_bounds(cover, args, rng, bar)
            c.pop("poses"), c.pop("bounds")
            report["covers"][cover] = c
            errs = model_errors(args.out, cover) or model_errors(Path("experiments/results"), cover)
            if errs is not None:
                report["model_mae"][cover] = errs
    report["seconds"] = time.perf_counter() - start
    fileio.atomic_write_json(args.out / "information_ceiling.json", report)
    text = markdown(report)
    fileio.atomic_write_text(args.out / "information_ceiling.md", text)
    plot(report, args.out / "information_ceiling.png")
    print(text)


if __name__ == "__main__":
    main()
