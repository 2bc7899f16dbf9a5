"""The capacitance benchmark (`python -m capsim.bench capacitance` is its command).

The reference solver against exact results (and FastCap2 on the same triangles, where
installed), its convergence on the sensor-over-limb scene, the fast path against the reference
on the stored validation poses (both modes), and throughput and latency of both paths; `markdown`
turns the numbers into the report.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
import torch

from capsim import fileio, resources
from capsim.sensing import electrostatics, limb_samples, meshing
from capsim.sensing.fastpath.solves import geometry_sensor, load_poses, tolerance
from capsim.sensing.layout import Resolution
from capsim.sensing.sensor import Sensor

__all__ = ["VALIDATION", "capacitance", "convergence", "exact_values", "fast_vs_reference", "fastcap2_matrix",
           "machine", "markdown", "throughput"]

PF = 1e12
VALIDATION = resources.benchmark_data()
"""The stored validation poses (experiments/data/)."""


def machine() -> str:
    """A one-line description of this machine."""
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def _timed(fn, *args):
    start = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - start


def fastcap2_matrix(meshes) -> np.ndarray | None:
    """The Maxwell matrix from FastCap2 (multipole BEM) on the same triangles, if installed."""
    try:
        import fastcap2
        import fastcap2_core
    except ImportError:
        return None
    problem = fastcap2.Problem(title="capsim")
    for k, mesh in enumerate(meshes):
        surface = fastcap2.Surface(name=f"c{k}")
        for tri in np.asarray(mesh.vertices)[np.asarray(mesh.faces)]:
            # Surface.add_tri raises TypeError in fastcap2 2.1; the core method works.
            fastcap2_core.Surface._add_tri(surface, *(tuple(float(v) for v in p) for p in tri))
        problem.add(surface)
    return np.array(problem.solve())


def exact_values() -> list[dict]:
    """Sphere, thin disk and coaxial disks: computed (and FastCap2 on the same mesh) vs exact."""
    eps0 = electrostatics.EPS0
    sphere, disk, upper = meshing.sphere(1.0, 4), meshing.disk_sheet(1.0, 10), meshing.disk_sheet(1.0, 10)
    upper.apply_translation([0, 0, 1.0])
    cases = [
        ("sphere R=1 m (5120 panels)", [sphere], 4 * np.pi * eps0, lambda c: c[0, 0]),
        (f"thin disk R=1 m ({len(disk.faces)} panels)", [disk], 8 * eps0, lambda c: c[0, 0]),
        ("coaxial disks a=1 m, gap=a (+-V/2)", [disk, upper], 7.28313993 * eps0, lambda c: 0.5 * (c[0, 0] - c[0, 1])),
    ]
    rows = []
    for name, meshes, exact, value in cases:
        c, t = _timed(electrostatics.capacitance_matrix, meshes)
        row = {"case": name, "exact": exact, "computed": value(c), "seconds": t}
        row["relative_error"] = row["computed"] / exact - 1
        peer, t_peer = _timed(fastcap2_matrix, meshes)
        if peer is not None:
            row.update(fastcap2=value(peer), fastcap2_relative_error=value(peer) / exact - 1, fastcap2_seconds=t_peer)
        rows.append(row)
    return rows


def convergence(quick: bool) -> list[dict]:
    """Limb-induced increase per electrode at coarser, reference (1.0) and finer resolutions."""
    rows = []
    factors = (0.7, 1.0) if quick else (0.7, 1.0, 1.4, 2.0)
    for gap in (0.01, 0.03):
        radius = 0.04
        limb = np.array([[-0.25, 0.01, -gap - radius, 0.25, 0.01, -gap - radius, radius]])
        results = {}
        for factor in factors:
            sensor = Sensor(resolution=Resolution().scaled(factor), body_ground_capacitance=None)
            free = sensor.capacitance(np.zeros((0, 7)), method="reference", mode="grounded")
            with_limb, seconds = _timed(sensor.capacitance, limb, "reference", "grounded")
            results[factor] = (with_limb - free, seconds)
        finest = results[max(factors)][0]
        for factor, (increase, seconds) in results.items():
            rows.append({
                "gap_cm": gap * 100, "resolution": factor, "seconds": seconds,
                "increase_pf": (increase * PF).tolist(),
                "max_change_vs_finest": float(np.max(np.abs(increase / finest - 1))),
            })
    return rows


def fast_vs_reference(geometry: str) -> dict | None:
    """Fast path against the stored reference solves of the validation poses, both modes."""

    folder = VALIDATION / f"fastpath_validation_{geometry}"
    if not folder.exists():
        return None
    poses = load_poses(folder)
    sensor = geometry_sensor(geometry)
    free_readings = fileio.load_arrays(folder / "free_space.npz", ("grounded", "floating"))
    report = {"poses": len(poses.capsules)}
    for mode in ("grounded", "floating"):
        reference = getattr(poses, mode)
        fast = np.array([sensor.capacitance(c, "fast", mode) for c in poses.capsules])
        increase = np.abs(reference - free_readings[mode])
        error = np.abs(fast - reference)
        ok = error <= tolerance(increase)
        relative = error / np.maximum(increase, 1e-18)
        report[mode] = {
            "fraction_of_poses_within_tolerance": float(np.mean(ok.all(axis=1))),
            "fraction_of_readings_within_tolerance": float(np.mean(ok)),
            "abs_error_pf_percentiles_50_95_max": [float(v) for v in np.percentile(error * PF, [50, 95, 100])],
            "rel_error_of_increase_percentiles_50_95": [float(v) for v in np.percentile(relative, [50, 95])],
            "by_kind": {k: float(np.mean(ok.all(axis=1)[poses.kind == k])) for k in limb_samples.KINDS},
        }
    return report


def throughput(geometry: str, batch: int = 20000) -> dict:
    """Fast-path readings per second (batched, best of five) and the median single-reading latency."""

    sensor = geometry_sensor(geometry)
    rng = np.random.default_rng(0)
    # Three capsules per limb, as the scene hands them over (arm: upper arm, forearm, hand);
    # shorter limbs are padded by repeating their last capsule, which leaves the union as it is.
    limbs = [limb_samples.sample_limb(rng)[1] for _ in range(64)]
    limbs = [np.concatenate([c, np.repeat(c[-1:], 3 - len(c), axis=0)]) for c in limbs]
    poses = np.stack([limbs[i % len(limbs)] for i in range(batch)])
    sensor.capacitance(poses[:10], "fast", "floating")
    # Best of five: the least disturbed by whatever else the machine runs.
    seconds = min(_timed(sensor.capacitance, poses, "fast", "floating")[1] for _ in range(5))
    single = []
    for i in range(200):
        _, s = _timed(sensor.capacitance, poses[i], "fast", "floating")
        single.append(s)
    return {
        "fast_readings_per_second": batch / seconds,
        "fast_single_reading_ms_median": 1e3 * float(np.median(single)),
        "torch_threads": torch.get_num_threads(),
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def markdown(results: dict) -> str:
    lines = [f"# Capacitance benchmark\n\nMachine: {results['machine']}\n", "## Exact values\n",
             "| case | exact (pF) | capsim (pF) | error | time (s) | FastCap2, same triangles | time (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in results["exact"]:
        peer = (f"{100 * r['fastcap2_relative_error']:+.3f} % | {r['fastcap2_seconds']:.2f}" if "fastcap2" in r
                else "not installed (`pip install -e .[bench]`) | ")
        lines.append(f"| {r['case']} | {r['exact'] * PF:.6g} | {r['computed'] * PF:.6g} | "
                     f"{100 * r['relative_error']:+.3f} % | {r['seconds']:.2f} | {peer} |")
    lines += ["\n## Convergence (limb R = 4 cm, 1 cm lateral; increase of C_ii, grounded)\n",
              "| gap (cm) | resolution | time (s) | increase per electrode (pF) | max change vs finest |",
              "|---|---|---|---|---|"]
    for r in results["convergence"]:
        inc = ", ".join(f"{v:.4f}" for v in r["increase_pf"])
        lines.append(f"| {r['gap_cm']:.0f} | {r['resolution']} | {r['seconds']:.1f} | {inc} | {100 * r['max_change_vs_finest']:.2f} % |")
    for geometry, report in results["fast_vs_reference"].items():
        if report is None:
            continue
        lines += [f"\n## Fast path vs reference ({geometry}, {report['poses']} validation poses)\n",
                  "Tolerance: |C_fast - C_ref| <= max(0.002 pF, 2 % of the reference increase).\n",
                  "| mode | poses within | readings within | abs error p50 / p95 / max (pF) | rel error p50 / p95 | straight / bent / end |",
                  "|---|---|---|---|---|---|"]
        for mode in ("grounded", "floating"):
            m = report[mode]
            a = m["abs_error_pf_percentiles_50_95_max"]
            r = m["rel_error_of_increase_percentiles_50_95"]
            k = m["by_kind"]
            lines.append(f"| {mode} | {100 * m['fraction_of_poses_within_tolerance']:.1f} % | {100 * m['fraction_of_readings_within_tolerance']:.1f} % | "
                         f"{a[0]:.4f} / {a[1]:.4f} / {a[2]:.4f} | {100 * r[0]:.2f} % / {100 * r[1]:.2f} % | "
                         f"{100 * k['straight']:.0f} / {100 * k['bent']:.0f} / {100 * k['end']:.0f} % |")
    lines += ["\n## Speed\n", "| path | readings per second (batched) | one reading (ms) |", "|---|---|---|"]
    for geometry, t in results["throughput"].items():
        lines.append(f"| fast ({geometry}) | {t['fast_readings_per_second']:.0f} | {t['fast_single_reading_ms_median']:.3f} |")
    ref = [r for r in results["convergence"] if r["resolution"] == 1.0]
    lines.append("| reference | " + ", ".join(f"{1 / r['seconds']:.2f} (gap {r['gap_cm']:.0f} cm)" for r in ref) + " | " +
                 ", ".join(f"{1e3 * r['seconds']:.0f}" for r in ref) + " |")
    return "\n".join(lines) + "\n"


def capacitance(quick: bool = False) -> dict:
    """The capacitance benchmark's numbers (module docstring); `quick` skips the finest convergence level."""
    results = {"machine": machine(), "exact": exact_values(), "convergence": convergence(quick)}
    results["fast_vs_reference"] = {g: fast_vs_reference(g) for g in ("bare", "cloth")}
    results["throughput"] = {g: throughput(g) for g in ("bare", "cloth") if results["fast_vs_reference"][g] is not None}
    return results
