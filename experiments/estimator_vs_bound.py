"""The estimators' error beside the Cramér-Rao bound, per output and height band.

The shipped MLP (`assets/estimator_gown.pt`) and the likelihood estimator
(`capsim.learning.likelihood.Likelihood`) read windows simulated as `capsim.sensing.ceiling`'s
bound assumes: a straight limb of radius 3.75 cm (the ceiling report's) under the gown at a static
pose, the fast path's floating readings, a fresh readout per pose (`ReadoutConfig()` defaults, both
drifts drawn from their stationary distribution, no EMI). Two slices per height band: 'axis' (p_y
= 0, theta = 0; its 4-5 cm band is the dressing trials' operating point) and 'S' (p_y and both
angles uniform over S, the plate at least 6 mm from the limb, as in the ceiling report's bands).

Per output: the MAE, the mean error (bias) and the ratio MAE / (0.798 sigma_CRLB), taken per pose
and averaged (1 for an unbiased Gaussian estimator at the bound, however the bound varies over
the band); beside it the same ratio against the bound with S's spread as a Gaussian prior (the
fairer ceiling for a network that has learnt S). The likelihood estimator is scored on its first
window after `reset` ('one window', what the bound is about) and tracked: the same pose and
readout read on, 10 more calls 10 frames apart ('tracked 1 s', whose last call has seen 150
frames; also against the bound of 150 frames, the drifts constant over them).

    OMP_NUM_THREADS=1 python experiments/estimator_vs_bound.py [--axis-poses 200] [--s-poses 150] [--seed 0]
        [--out experiments/results]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from capsim import fileio
from capsim.constants import WINDOW
from capsim.learning.estimators import make_estimator
from capsim.learning.likelihood import Likelihood
from capsim.sensing import ceiling
from capsim.sensing.readout import ReadoutConfig, Teensy
from capsim.sensing.sensor import Sensor

BANDS_CM = ((1, 2), (2, 3), (3, 4), (4, 5), (5, 7), (7, 10))
OPERATING_BAND = (4, 5)
POOLED_CM = (2, 5)
"""The band of issue 25's target, pooled from the bands inside it."""
SLICES = ("axis", "S")
RADIUS = 0.0375
S_LOW = np.array([-0.10, 0.0, -math.pi / 8, -math.pi / 8])
S_HIGH = np.array([0.10, 0.15, math.pi / 8, math.pi / 8])
PRIOR_STD = (S_HIGH - S_LOW) / math.sqrt(12)
"""Standard deviation of y uniform over S [m, m, rad, rad]."""
MIN_CLEARANCE = 0.006
"""Smallest plate-to-limb clearance [m] of an 'S' pose (the ceiling report's)."""
TRACK_CALLS = 10
STRIDE = 10
"""Frames between tracked calls (10 Hz at 100 Hz)."""
FRAMES = WINDOW + STRIDE * TRACK_CALLS
MAE_PER_SIGMA = math.sqrt(2 / math.pi)
"""MAE / standard deviation of a Gaussian (0.798)."""
GROSS = 3.0
"""An error beyond GROSS sigma_CRLB is gross: 0.27 % of an efficient Gaussian estimator's."""
TARGET_RATIO = 1.5
TO_REPORT = np.array([100.0, 100.0, 180 / math.pi, 180 / math.pi])
"""SI -> (cm, cm, deg, deg)."""
KEYS = tuple(f"{o}_{u}" for o, u in zip(ceiling.OUTPUTS, ("cm", "cm", "deg", "deg")))
ESTIMATES = ("mlp", "likelihood_one_window", "likelihood_tracked")
LABELS = {"mlp": "MLP", "likelihood_one_window": "likelihood, one window", "likelihood_tracked": "likelihood, tracked 1 s"}


def draw_poses(rng: np.random.Generator, where: str, band_cm: tuple[float, float], n: int) -> np.ndarray:
    """n labels (n, 4) with p_z uniform in the band: on the axis (p_y = theta = 0) or uniform over S,
    redrawn where the plate comes within MIN_CLEARANCE of the limb."""
    if where == "axis":
        y = np.zeros((n, 4))
        y[:, 1] = rng.uniform(band_cm[0] / 100, band_cm[1] / 100, n)
        return y
    accepted = np.empty((0, 4))
    while len(accepted) < n:
        y = rng.uniform(S_LOW, S_HIGH, (2 * n, 4))
        y[:, 1] = rng.uniform(band_cm[0] / 100, band_cm[1] / 100, 2 * n)
        accepted = np.vstack([accepted, y[ceiling.limb_clearance(y, RADIUS) >= MIN_CLEARANCE]])
    return accepted[:n]


def read_frames(sensor: Sensor, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Counts (n, FRAMES, 6) at the static poses y (n, 4), each from a fresh readout seeded from rng."""
    capacitance = sensor.capacitance(ceiling.straight_limb(y, RADIUS), method="fast", mode="floating")
    return np.stack([Teensy(ReadoutConfig(), int(rng.integers(2**31))).read_batch(np.tile(c, (FRAMES, 1)))
                     for c in capacitance])


def bounds(sensor: Sensor, y: np.ndarray) -> dict[str, np.ndarray]:
    """The bounds (n, 4) on the standard deviation at labels y (n, 4), the radius known: one window,
    one window with S's prior, and the FRAMES frames a tracked estimate has seen."""
    jac, m = ceiling.jacobian(ceiling.limb_readings(sensor, RADIUS), y)
    one = ceiling.window_covariance(m, window=WINDOW)
    return {"one_window": ceiling.crb(jac, one), "one_window_prior": ceiling.crb(jac, one, PRIOR_STD),
            "tracked_frames": ceiling.crb(jac, ceiling.window_covariance(m, window=FRAMES))}


def estimates(mlp, likelihood: Likelihood, frames: np.ndarray) -> dict[str, np.ndarray]:
    """Each estimate (n, 4) from the frames (n, FRAMES, 6): the MLP and the likelihood on the first
    window, the likelihood after TRACK_CALLS more calls on the same pose."""
    first, tracked = [], []
    for f in frames:
        likelihood.reset()
        first.append(likelihood(f[:WINDOW], np.full(4, np.nan)))
        for k in range(1, TRACK_CALLS + 1):
            last = likelihood(f[k * STRIDE:k * STRIDE + WINDOW], np.full(4, np.nan))
        tracked.append(last)
    return {"mlp": mlp.network.predict(frames[:, :WINDOW].astype(float)),
            "likelihood_one_window": np.array(first), "likelihood_tracked": np.array(tracked)}


def ratio(errors: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """Mean over poses of |error| / (MAE_PER_SIGMA bound) per output (4,)."""
    return np.mean(np.abs(errors) / (MAE_PER_SIGMA * bound), axis=0)


def as_dict(values: np.ndarray) -> dict[str, float]:
    """Per output (4,) in SI -> {key: value in cm / deg}."""
    return dict(zip(KEYS, (np.asarray(values) * TO_REPORT).tolist()))


def summarise(y: np.ndarray, bound: dict[str, np.ndarray], est: dict[str, np.ndarray], band_cm) -> dict:
    """Per output and estimate: MAE, bias and the ratios; per bound its MAE (0.798 x mean bound)."""
    row = {"band_cm": list(band_cm), "poses": len(y),
           "bound_mae": {name: as_dict(MAE_PER_SIGMA * b.mean(axis=0)) for name, b in bound.items()}, "estimates": {}}
    for name, e in est.items():
        errors = e - y
        out = {"mae": as_dict(np.abs(errors).mean(axis=0)), "bias": as_dict(errors.mean(axis=0)),
               "ratio": dict(zip(KEYS, ratio(errors, bound["one_window"]).tolist())),
               "ratio_prior": dict(zip(KEYS, ratio(errors, bound["one_window_prior"]).tolist())),
               "gross_share": dict(zip(KEYS, np.mean(np.abs(errors) > GROSS * bound["one_window"], axis=0).tolist()))}
        if name == "likelihood_tracked":
            out["ratio_tracked_frames"] = dict(zip(KEYS, ratio(errors, bound["tracked_frames"]).tolist()))
        row["estimates"][name] = out
    return row


def run_slice(where: str, n: int, seed: int, sensor: Sensor, mlp, likelihood: Likelihood) -> list[dict]:
    """The summaries per band of the slice, and of the pooled 2-5 cm band."""
    raw = []
    for b, band in enumerate(BANDS_CM):
        rng = np.random.default_rng([seed, SLICES.index(where), b])
        y = draw_poses(rng, where, band, n)
        raw.append((band, y, bounds(sensor, y), estimates(mlp, likelihood, read_frames(sensor, y, rng))))
    rows = [summarise(y, bd, est, band) for band, y, bd, est in raw]
    inside = [r for r in raw if POOLED_CM[0] <= r[0][0] and r[0][1] <= POOLED_CM[1]]
    pooled = (np.concatenate([r[1] for r in inside]),
              {k: np.concatenate([r[2][k] for r in inside]) for k in inside[0][2]},
              {k: np.concatenate([r[3][k] for r in inside]) for k in inside[0][3]})
    rows.append({**summarise(*pooled, POOLED_CM), "pooled": True})
    return rows


def git_commit() -> str:
    """The checkout's commit (short hash), 'unknown' outside git."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def band_name(row: dict) -> str:
    low, high = row["band_cm"]
    return f"{low}-{high}" + (" (pooled)" if row.get("pooled") else "")


def markdown(report: dict) -> str:
    """The report as Markdown."""
    lines = ["# Estimators beside the Cramér-Rao bound, per output and height band", "",
             (f"Machine: {report['machine']}; OMP_NUM_THREADS={report['omp_num_threads']}; capsim at commit "
              f"{report['commit']}; {report['cpu_seconds']:.0f} CPU seconds. `python experiments/estimator_vs_bound.py "
              f"--axis-poses {report['poses']['axis']} --s-poses {report['poses']['S']} --seed {report['seed']}`."), "",
             (f"Gown, straight limb of radius {100 * report['radius_m']:g} cm, static poses, one fresh readout per pose "
              "(`ReadoutConfig()` defaults: white noise 0.2-1 count, rounding, 0.1-count pin drift, 1e-3 gain drift, "
              "drifts stationary). MLP: `assets/estimator_gown.pt` on the first 50-sample window. Likelihood: its "
              "first window after `reset`, and tracked (10 more calls 10 frames apart on the same pose and readout). "
              "Ratio = mean over poses of |error| / (0.798 sigma_CRLB), sigma_CRLB the one-window bound at the pose "
              f"with the radius known: 1 is the bound, the target is at most {TARGET_RATIO}. Slices: 'axis' is p_y = 0, "
              "theta = 0 (the operating point is its 4-5 cm band); 'S' is p_y in [-10, 10] cm and both angles in "
              "[-22.5, 22.5] deg, uniform."), ""]
    op = next(r for r in report["slices"]["axis"] if r["band_cm"] == list(OPERATING_BAND) and not r.get("pooled"))
    lines += [f"## Operating point: centred, theta = 0, p_z 4-5 cm ({op['poses']} poses)", "",
              "| estimate | quantity | " + " | ".join(KEYS) + " |", "|---|---|" + "---:|" * 4,
              "| bound | 0.798 x mean sigma_CRLB | " + " | ".join(f"{v:.3f}" for v in op["bound_mae"]["one_window"].values()) + " |"]
    for name in ESTIMATES:
        e = op["estimates"][name]
        for label, key in (("MAE", "mae"), ("bias", "bias"), ("**ratio**", "ratio")):
            cells = " | ".join((f"**{v:.2f}**" if key == "ratio" else f"{v:.3f}") for v in e[key].values())
            lines.append(f"| {LABELS[name]} | {label} | {cells} |")
    for where in SLICES:
        lines += ["", f"## Ratio per height band, slice '{where}'", "",
                  ("Cells: ratio to the unbiased bound [ratio to the bound with S's prior] (MAE in cm / deg). "
                   "Rows 'bound' give 0.798 x the mean bound (unbiased [with the prior]). The tracked likelihood's "
                   "ratio to the 150-frame bound is in the JSON."), "",
                  "| p_z cm | poses | estimate | " + " | ".join(KEYS) + " |", "|---|---:|---|" + "---:|" * 4]
        for row in report["slices"][where]:
            b = row["bound_mae"]
            lines.append(f"| {band_name(row)} | {row['poses']} | bound | "
                         + " | ".join(f"{b['one_window'][k]:.3g} [{b['one_window_prior'][k]:.3g}]" for k in KEYS) + " |")
            for name in ESTIMATES:
                e = row["estimates"][name]
                lines.append(f"| {band_name(row)} | {row['poses']} | {LABELS[name]} | "
                             + " | ".join(f"{e['ratio'][k]:.2f} [{e['ratio_prior'][k]:.2f}] ({e['mae'][k]:.2f})"
                                          for k in KEYS) + " |")
        lines += ["", (f"Gross errors, slice '{where}': share of poses with |error| > {GROSS:g} sigma_CRLB "
                       "(0.3 % for an efficient Gaussian estimator); p_y, p_z, theta_y, theta_z."), "",
                  "| p_z cm | " + " | ".join(LABELS[name] for name in ESTIMATES) + " |", "|---|" + "---|" * len(ESTIMATES)]
        for row in report["slices"][where]:
            lines.append(f"| {band_name(row)} | " + " | ".join(
                ", ".join(f"{v:.1%}" for v in row["estimates"][name]["gross_share"].values()) for name in ESTIMATES) + " |")
    lines += ["", ("Caveats: the bound is local and for unbiased estimators (an estimator that leans on a prior, as "
                   "the MLP does on S, can go under it where the window says little); the windows are those of the "
                   "bound's own model (fast path, straight limb of one known radius, static pose), so the MLP, "
                   "trained on moving windows along real limbs, is scored off its training distribution; the "
                   "likelihood estimator estimates the radius under its prior, the bound knows it."), ""]
    return "\n".join(lines)


def plot(report: dict, path: Path) -> None:
    """Ratio against height per output, one line per estimate, a row per slice."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter

    fig, axes = plt.subplots(len(SLICES), 4, figsize=(16, 3.8 * len(SLICES)), squeeze=False)
    for r, where in enumerate(SLICES):
        rows = [row for row in report["slices"][where] if not row.get("pooled")]
        centres = [sum(row["band_cm"]) / 2 for row in rows]
        for k, key in enumerate(KEYS):
            ax = axes[r][k]
            for name, style in zip(ESTIMATES, ("C3o-", "C0s-", "C2^-")):
                ax.plot(centres, [row["estimates"][name]["ratio"][key] for row in rows], style, label=LABELS[name])
            ax.axhline(1.0, color="k", ls="--", lw=0.8)
            ax.axhline(TARGET_RATIO, color="0.4", ls="--", lw=0.8)
            if where == "axis":
                ax.axvspan(*OPERATING_BAND, color="0.9", zorder=0)
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
            ax.set_xlabel("p_z [cm]")
            ax.set_ylabel("MAE / (0.798 sigma_CRLB)")
            ax.set_title(f"{where}: {key}")
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Estimator error over the one-window Cramér-Rao bound (gown; dashed: 1 and 1.5; shaded: the operating point)")
    fig.tight_layout()
    fileio.atomic_write_with(path, lambda h: fig.savefig(h, format="png", dpi=100))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axis-poses", type=int, default=200, help="poses per band on the axis slice")
    parser.add_argument("--s-poses", type=int, default=150, help="poses per band over S")
    parser.add_argument("--model", type=Path, default=Path("assets/estimator_gown.pt"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    start = time.process_time()
    sensor = Sensor(cover="gown")
    mlp = make_estimator("model", model=args.model, cover="gown", desired=np.zeros(4))
    likelihood = Likelihood(sensor, ReadoutConfig())
    poses = {"axis": args.axis_poses, "S": args.s_poses}
    report = {"machine": f"{platform.machine()}, {os.cpu_count()} CPU cores", "commit": git_commit(),
              "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "seed": args.seed, "poses": poses,
              "model": args.model.name, "radius_m": RADIUS, "bands_cm": [list(b) for b in BANDS_CM],
              "outputs": list(KEYS), "track_calls": TRACK_CALLS, "stride_frames": STRIDE,
              "slices": {where: run_slice(where, poses[where], args.seed, sensor, mlp, likelihood) for where in SLICES}}
    report["cpu_seconds"] = time.process_time() - start
    text = markdown(report)
    args.out.mkdir(parents=True, exist_ok=True)
    fileio.atomic_write_json(args.out / "estimator_vs_bound.json", report)
    fileio.atomic_write_text(args.out / "estimator_vs_bound.md", text)
    plot(report, args.out / "estimator_vs_bound.png")
    print(text)


if __name__ == "__main__":
    main()
