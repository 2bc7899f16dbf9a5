"""The likelihood estimator (`capsim.learning.likelihood`) at the operating point, beside the bound.

At the operating point of the dressing trials (a straight limb centred under the plate, theta = 0,
p_z uniform in 4-5 cm, gown, the readout's default noise and drifts) each trial draws a pose and a
fresh readout (its drifts from their stationary distribution) and reads 50 static frames. The
estimator starts from nothing (`reset`) and estimates that one window ("one window", what the
Cramer-Rao bound is about); it then tracks the same static pose over 10 more calls at 10 Hz on
sliding windows of the same readout ("tracked", whose drift is the same throughout). Per output:
the MAE next to MAE_PER_SIGMA x the bound `capsim.sensing.ceiling.crb` at each trial's pose (the MAE
of an unbiased Gaussian estimator at the bound), with the radius known (the ceiling report's
bound) and with the radius unknown but for the estimator's prior. The limb radius is 3.75 cm
(the ceiling report's) and 3.0 cm (a small forearm, 7 mm under the prior's mean).

Timing: milliseconds per call on one thread along a tracked trajectory (the pose moving at up to
0.3 cm/s and 2.5 deg/s), and of the first call after `reset` (the grid start), for both covers.

    OMP_NUM_THREADS=1 python experiments/bench_likelihood.py [--trials 200] [--seed 0] [--out experiments/results]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from capsim import fileio
from capsim.constants import WINDOW
from capsim.learning.likelihood import STEPS, Likelihood
from capsim.sensing import ceiling
from capsim.sensing.readout import ReadoutConfig, Teensy
from capsim.sensing.sensor import Sensor

MAE_PER_SIGMA = math.sqrt(2 / math.pi)
"""MAE / standard deviation of a Gaussian (0.798)."""
TO_REPORT = np.array([100.0, 100.0, 180 / math.pi, 180 / math.pi])
"""SI -> (cm, cm, deg, deg)."""
KEYS = ("p_y_cm", "p_z_cm", "theta_y_deg", "theta_z_deg")
RADII = (0.0375, 0.030)
TRACK_CALLS = 10
STRIDE = 10
"""Frames between calls (10 Hz at 100 Hz)."""
TARGET_RATIO = 1.5


def windows(sensor: Sensor, y: np.ndarray, radius: float, seed: int, calls: int) -> np.ndarray:
    """Windows (calls, 50, 6) of counts at a static pose, 10 frames apart, from one fresh readout."""
    capacitance = sensor.capacitance(ceiling.straight_limb(y, radius), method="fast", mode="floating")
    frames = Teensy(ReadoutConfig(), seed).read_batch(np.tile(capacitance, (WINDOW + STRIDE * (calls - 1), 1)))
    return np.stack([frames[i * STRIDE: i * STRIDE + WINDOW] for i in range(calls)])


def bounds(sensor: Sensor, estimator: Likelihood, y: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The bound (4,) at label y with the radius known, and with it a nuisance under the estimator's prior."""
    steps = np.r_[ceiling.DEFAULT_STEPS, 2.5e-4]  # `ceiling.jacobian`'s central differences, the radius added
    x = np.r_[y, radius]
    values = estimator.readings(np.vstack([x[None], x + np.diag(steps), x - np.diag(steps)]))
    m, jac = values[0], ((values[1:6] - values[6:]) / (2 * steps[:, None])).T
    cov = ceiling.window_covariance(m, ReadoutConfig(), WINDOW)
    known = ceiling.crb(jac[:, :4], cov)
    prior = np.r_[np.full(4, np.inf), estimator.radius_std]
    unknown = ceiling.crb(jac, cov, prior_std=prior)[:4]
    return known, unknown


def operating_point(radius: float, trials: int, seed: int) -> dict:
    """MAE and bias (one window, tracked) and the bounds at the operating point for a limb of `radius`."""
    sensor = Sensor(cover="gown")
    estimator = Likelihood(sensor, ReadoutConfig())
    rng = np.random.default_rng([seed, round(radius * 1e4)])
    first, tracked, known, unknown = [], [], [], []
    for _ in range(trials):
        y = np.array([0.0, rng.uniform(0.04, 0.05), 0.0, 0.0])
        estimator.reset()
        calls = windows(sensor, y, radius, int(rng.integers(2**31)), TRACK_CALLS + 1)
        estimates = [estimator(w, np.full(4, np.nan)) for w in calls]
        first.append((estimates[0] - y) * TO_REPORT)
        tracked.append((estimates[-1] - y) * TO_REPORT)
        k, u = bounds(sensor, estimator, y, radius)
        known.append(k * TO_REPORT)
        unknown.append(u * TO_REPORT)
    bound_mae = MAE_PER_SIGMA * np.sqrt(np.mean(np.square(known), axis=0))
    prior_mae = MAE_PER_SIGMA * np.sqrt(np.mean(np.square(unknown), axis=0))
    out = {"radius_m": radius, "trials": trials,
           "bound_mae_known_radius": dict(zip(KEYS, bound_mae.tolist())),
           "bound_mae_radius_prior": dict(zip(KEYS, prior_mae.tolist()))}
    for name, errors in (("one_window", np.array(first)), ("tracked", np.array(tracked))):
        mae = np.abs(errors).mean(axis=0)
        out[f"mae_{name}"] = dict(zip(KEYS, mae.tolist()))
        out[f"bias_{name}"] = dict(zip(KEYS, errors.mean(axis=0).tolist()))
        out[f"ratio_{name}"] = dict(zip(KEYS, (mae / bound_mae).tolist()))
    return out


def timing(cover: str, seed: int, calls: int = 300) -> dict:
    """Milliseconds per call along a slowly moving tracked pose (first call apart) under `cover`."""
    sensor = Sensor(cover=cover)
    estimator = Likelihood(sensor, ReadoutConfig())
    t = np.arange(calls) * 0.1
    start = 0.045 if cover == "gown" else 0.02
    y = np.column_stack([0.01 * np.sin(t / 3), start + 0.01 * np.sin(t / 5), np.radians(10) * np.sin(t / 4),
                         np.radians(10) * np.sin(t / 6)])
    capacitance = sensor.capacitance(ceiling.straight_limb(np.repeat(y, STRIDE, axis=0), 0.035))
    frames = Teensy(ReadoutConfig(), seed).read_batch(np.vstack([np.tile(capacitance[:1], (WINDOW, 1)), capacitance]))
    times, cpu, errors = [], [], []
    for i in range(calls):
        window = frames[(i + 1) * STRIDE: (i + 1) * STRIDE + WINDOW]
        begin, begin_cpu = time.perf_counter(), time.process_time()
        estimate = estimator(window, np.full(4, np.nan))
        times.append(1e3 * (time.perf_counter() - begin))
        cpu.append(1e3 * (time.process_time() - begin_cpu))
        errors.append(np.abs(estimate - y[i]) * TO_REPORT)
    warm = np.array(times[1:])
    first = []
    for i in range(20):  # the first call after `reset`, the process warm
        estimator.reset()
        begin = time.perf_counter()
        estimator(frames[i * STRIDE: i * STRIDE + WINDOW], np.full(4, np.nan))
        first.append(1e3 * (time.perf_counter() - begin))
    probe = estimator.readings(np.r_[y[0], 0.035][None] + np.vstack([np.zeros(5), np.diag(STEPS)]))
    begin = time.perf_counter()
    for _ in range(100):
        estimator.readings(np.r_[y[0], 0.035][None] + np.vstack([np.zeros(5), np.diag(STEPS)]))
    batch_ms = 10 * (time.perf_counter() - begin)
    return {"cover": cover, "calls": calls, "first_call_ms": float(np.median(first)), "median_ms": float(np.median(warm)),
            "p95_ms": float(np.percentile(warm, 95)), "max_ms": float(warm.max()),
            "median_cpu_ms": float(np.median(cpu[1:])), "fast_path_batch_ms": batch_ms, "batch_shape": list(probe.shape),
            "tracked_mae": dict(zip(KEYS, np.mean(errors[10:], axis=0).tolist()))}


def markdown(results: dict) -> str:
    """The results as Markdown tables."""
    lines = ["# Likelihood estimator: speed, and error beside the Cramér-Rao bound", "",
             (f"Machine: {results['machine']}; OMP_NUM_THREADS={results['omp_num_threads']}. "
             f"`python experiments/bench_likelihood.py --trials {results['trials']} --seed {results['seed']}`."), "",
             "## Milliseconds per estimate (one thread)", "",
             ("| cover | median | median CPU | 95th percentile | max | first call after reset (median of 20) | one fast-path batch of 6 "
             "| tracked MAE (cm, cm, deg, deg) |"),
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for row in results["timing"]:
        mae = ", ".join(f"{v:.2f}" for v in row["tracked_mae"].values())
        lines.append(f"| {row['cover']} | {row['median_ms']:.2f} | {row['median_cpu_ms']:.2f} | {row['p95_ms']:.2f} | "
                     f"{row['max_ms']:.2f} | {row['first_call_ms']:.2f} | {row['fast_path_batch_ms']:.2f} | {mae} |")
    lines += ["", ("A call after the first evaluates the fast path on three batches of six poses (the start's batch is "
              "kept from the call before); the first after `reset` on the grid (16 poses) and six batches. Wall times on a machine "
              "shared with other work vary by a factor of two or more between runs; the fast path's batch, timed in "
              "the same run, is the yardstick."), "", ("Tracked along p_y = 1 cm sin(t / 3 s), p_z = start + 1 cm sin(t / 5 s), theta_y, theta_z = "
              "10 deg sin(t / 4 s), sin(t / 6 s); limb radius 3.5 cm."), "",
              "## Operating point: centred, theta = 0, p_z 4-5 cm, gown, default noise and drifts", "",
              ("MAE per output; the bound is 0.798 x the Cramér-Rao bound on the standard deviation (the MAE "
              "of an unbiased Gaussian estimator at the bound), RMS over the trials' poses; ratio = MAE / bound "
              f"(target: at most {TARGET_RATIO})."), "",
              "| radius | estimate | " + " | ".join(KEYS) + " |", "|---|---|" + "---:|" * len(KEYS)]
    for row in results["operating_point"]:
        r = f"{100 * row['radius_m']:.2f} cm"
        for label, key in (("bound, radius known", "bound_mae_known_radius"),
                           ("bound, radius from the prior", "bound_mae_radius_prior"),
                           ("MAE, one window", "mae_one_window"), ("bias, one window", "bias_one_window"),
                           ("ratio, one window", "ratio_one_window"), ("MAE, tracked 1 s", "mae_tracked"),
                           ("bias, tracked 1 s", "bias_tracked"), ("ratio, tracked 1 s", "ratio_tracked")):
            lines.append(f"| {r} | {label} | " + " | ".join(f"{v:.3f}" for v in row[key].values()) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200, help="trials per radius at the operating point")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores",
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "trials": args.trials, "seed": args.seed,
        "timing": [timing(cover, args.seed) for cover in ("gown", "wet_cloth")],
        "operating_point": [operating_point(radius, args.trials, args.seed) for radius in RADII],
    }
    text = markdown(results)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    fileio.atomic_write_json(args.out / "likelihood_bench.json", results)
    fileio.atomic_write_text(args.out / "likelihood_bench.md", text)


if __name__ == "__main__":
    main()
