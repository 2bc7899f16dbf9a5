"""Where bathing breaks with a perfect estimate: the bathing sweeps of experiments/sweeps/ in one report.

Reads the sweep.json of each bathing sweep (run with `python -m capsim.sweep SPEC --out
SWEEPS/NAME`, as `bash experiments/reproduce.sh` does) and writes bathing_sweeps.json,
bathing_sweeps.md (per value and scenario: success, force, the sensor's height, how much of the
time the cloth touched the skin, the stalls, and the fraction of the powder wiped in each band at
0 Pa and at 5 mmHg) and bathing_sweeps.png (per sweep and scenario: the fraction of the +-2 cm
band wiped against the wipe threshold, and the fraction wiped against the distance from the top
line, one line per value) into --out. The wipe rule is passive, so every trial reports all
thresholds at once.

Beside the measurements it states a bound that the setpoint puts on the part of the cloth held
flat under the plate: with the sensor exactly at the paper's y_desired p_z = 1 cm over the crown
of the limb, a pile of thickness t and modulus E is compressed by t - 1 cm and presses
E (t - 1 cm) / t at the crown (`setpoint_pressure`), and reaches the skin only where the limb
falls by less than t - 1 cm below the crown (`reach_half_width`). The overhang beyond the plate
is not bound by it: it drapes.

    python experiments/bathing_sweeps.py [--sweeps runs/sweeps] [--out experiments/results]
"""

from __future__ import annotations

import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from sweep_reports import arguments, load_sweeps, write_report  # noqa: E402

from capsim.loop.policy import BATHING_TARGET  # noqa: E402
from capsim.loop.trial import SCENARIOS  # noqa: E402
from capsim.world import human, powder, robot, tissue, washcloth  # noqa: E402

SWEEPS = {
    "bathing_cloth_thickness": ("cloth_thickness", "cloth thickness (mm)", 1e3),
    "bathing_cloth_modulus": ("cloth_modulus", "pile modulus (kPa)", 1e-3),
    "bathing_tissue_modulus": ("tissue_modulus", "tissue modulus (kPa)", 1e-3),
    "bathing_arm_gains": ("arm_gains", "arm joint gain set", None),
    "bathing_arm_gains_plain_stop": ("arm_gains", "arm joint gain set, the plain 20 N stop", None),
}
"""Sweep name -> (its axis, the axis label, the factor from SI to the label's unit; None: a named value)."""


def _label(value, scale: float | None) -> str:
    return str(value) if scale is None else f"{value * scale:g}"


def setpoint_pressure(thickness: float = washcloth.THICKNESS, modulus: float = washcloth.COMPRESSIVE_MODULUS) -> float:
    """Largest mean pressure (Pa) of the linear cloth with the sensor exactly at y_desired's p_z."""
    return modulus * max(thickness - float(BATHING_TARGET[1]), 0.0) / thickness


def reach_half_width(radius: float, thickness: float = washcloth.THICKNESS) -> float:
    """Arc (m) either side of the top line that the uncompressed cloth under a flat plate reaches
    on a limb of `radius` with the sensor exactly at y_desired's p_z: where the skin falls by less
    than t - p_z below the crown, R (1 - cos(s / R)) <= t - p_z."""
    return _arc_within(radius, thickness - float(BATHING_TARGET[1]))


def _arc_within(radius: float, depth: float) -> float:
    """Arc (m) either side of a limb's top line where its surface falls by less than `depth` (m)
    below the crown: R (1 - cos(s / R)) <= depth; 0 for no depth."""
    return radius * math.acos(max(1.0 - depth / radius, -1.0)) if depth > 0 else 0.0


def powdered_radii(scenario: str) -> tuple[float, float]:
    """Smallest and largest radius (m) of the powdered segments of the scenario's limb over the
    evaluation participants."""
    limb = human.posture_limb(SCENARIOS[scenario].posture)
    radii = [human.get_person(name).segments(limb)[1][index]
             for name in human.EVALUATION_PARTICIPANTS for index, _, _ in powder.SEGMENTS[limb]]
    return min(radii), max(radii)


def _ordered(curve: dict) -> dict:
    """A threshold curve {"Pa": fraction} with its thresholds in increasing order."""
    return {key: curve[key] for key in sorted(curve, key=float)}


def _rows(sweep: dict, axis: str) -> list[dict]:
    rows = []
    for cell in sweep["cells"]:
        value = cell["params"][axis]
        thickness = value if axis == "cloth_thickness" else washcloth.THICKNESS
        modulus = value if axis == "cloth_modulus" else washcloth.COMPRESSIVE_MODULUS
        for scenario, r in cell["scenarios"].items():
            radii = powdered_radii(scenario)
            rows.append({"value": value, "scenario": scenario, "successes": r["successes"], "trials": r["trials"],
                         "force_stops": r["force_stops"], "fault_stops": r["faults_detected"], "stalls": r["stalls"],
                         "progress_cm": r["progress_cm"], "mean_force_n": r["mean_force_n"],
                         "max_force_n": r["max_force_n"], "mean_height_cm": r["mean_height_cm"],
                         "cloth_contact_fraction": r["cloth_contact_fraction"],
                         "removed_at_pa": _ordered(r["powder_removed_at_pa"]),
                         "removed_by_band_cm": {band: _ordered(curve) for band, curve in
                                                r["powder_removed_by_band_cm"].items()},
                         "removed_by_arc_cm": r["powder_removed_by_arc_cm"],
                         "setpoint_pressure_pa": setpoint_pressure(thickness, modulus),
                         "reach_half_width_m": [reach_half_width(radius, thickness) for radius in radii]})
    return sorted(rows, key=lambda r: (r["scenario"], r["value"]))


def _table(rows: list[dict], label: str, scale: float | None) -> list[str]:
    bands = list(rows[0]["removed_by_band_cm"])
    konya = f"{powder.KONYA_PRESSURE:.0f}"
    lines = [f"| {label} | scenario | success | force / fault stops | stalls | progress cm | mean / max force N "
             "| mean p_z cm | cloth contact | setpoint bound Pa | reach bound mm | "
             + " | ".join(f"wiped +-{b} cm at 0 / {konya} Pa" for b in bands) + " | wiped by arc 0 / 1 / 2 / 3 cm |",
             "|" + "---|" * (12 + len(bands))]
    for r in rows:
        lines.append(f"| {_label(r['value'], scale)} | {r['scenario']} | {r['successes']}/{r['trials']} | "
                     f"{r['force_stops']} / {r['fault_stops']} | {r['stalls']} | {r['progress_cm']:.0f} | "
                     f"{r['mean_force_n']:.2f} / {r['max_force_n']:.2f} | {r['mean_height_cm']:.2f} | "
                     f"{r['cloth_contact_fraction']:.3f} | {r['setpoint_pressure_pa']:.0f} | "
                     + "-".join(f"{1e3 * w:.0f}" for w in r["reach_half_width_m"]) + " | "
                     + " | ".join(f"{r['removed_by_band_cm'][b]['0']:.2f} / {r['removed_by_band_cm'][b][konya]:.2f}"
                                  for b in bands) + " | "
                     + " / ".join(f"{v:.2f}" for v in r["removed_by_arc_cm"].values()) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = arguments(__doc__.splitlines()[0], argv)

    report = {"default_wipe_pressure_pa": powder.MIN_PRESSURE,
              "default_setpoint_pressure_pa": setpoint_pressure(), "sweeps": {}}
    md = ["# Bathing sweeps (ground-truth estimate)", "",
          f"Each sweep varies one world parameter with the rest at its default (cloth {1e3 * washcloth.THICKNESS:g} mm, "
          f"pile modulus {washcloth.COMPRESSIVE_MODULUS / 1e3:g} kPa, capsim.world.washcloth; tissue "
          f"{tissue.MODULUS / 1e3:g} kPa, capsim.world.tissue; the arm's joint gains '{robot.DEFAULT_GAINS}'), "
          "4 participants x 2 trials per value unless the table says otherwise; 'progress' is the mean distance "
          "travelled along the limb, 'stalls' the traverses that ended by the stall rule short of the end, "
          "'cloth contact' the fraction of control ticks in which the cloth touched the skin. Success needs every "
          f"particle of the +-{100 * powder.BAND_HALF_WIDTH:g} cm band wiped at the default threshold "
          f"({powder.MIN_PRESSURE:.0f} Pa: touch and {100 * powder.WIPE_DISTANCE:g} cm of sliding); the 'wiped' columns "
          "are the mean fractions of each band at 0 Pa and at 5 mmHg, and by distance from the top line at 0 Pa. "
          "'setpoint bound' is E (t - 1 cm) / t, what the pile presses at the crown with the sensor exactly at the "
          "paper's p_z = 1 cm; 'reach bound' is how far either side of the top line the uncompressed pile under the "
          "flat plate then reaches the skin (R (1 - cos(s / R)) <= t - 1 cm), for the smallest and the largest "
          "radius of the powdered segments over the participants; the overhang beyond the plate is not bound by it.",
          ""]
    for name, sweep in load_sweeps(args.sweeps, SWEEPS).items():
        axis, label, scale = SWEEPS[name]
        rows = _rows(sweep, axis)
        report["sweeps"][name] = {"axis": axis, "rows": rows}
        md += [f"## {name}", "", *_table(rows, label, scale), ""]
    if not report["sweeps"]:
        print("no sweep found", file=sys.stderr)
        return 2

    names = list(report["sweeps"])
    scenarios = sorted({r["scenario"] for n in names for r in report["sweeps"][n]["rows"]})
    figure, axes = plt.subplots(len(names), 2 * len(scenarios), figsize=(4.2 * 2 * len(scenarios), 3.4 * len(names)),
                                squeeze=False)
    for row_axes, name in zip(axes, names):
        axis, label, scale = SWEEPS[name]
        for k, scenario in enumerate(scenarios):
            by_threshold, by_arc = row_axes[2 * k], row_axes[2 * k + 1]
            for r in (r for r in report["sweeps"][name]["rows"] if r["scenario"] == scenario):
                thresholds = [float(t) for t in r["removed_at_pa"]]
                by_threshold.plot(thresholds, list(r["removed_at_pa"].values()), marker="o", label=_label(r["value"], scale))
                by_arc.plot([float(a) for a in r["removed_by_arc_cm"]], list(r["removed_by_arc_cm"].values()), marker="o",
                            label=_label(r["value"], scale))
            by_threshold.axvline(powder.KONYA_PRESSURE, color="k", linestyle=":", linewidth=0.8)
            by_threshold.set(title=f"{scenario}: +-2 cm band", xlabel="wipe threshold (Pa; dotted: 5 mmHg)",
                             ylabel="fraction wiped", ylim=(-0.05, 1.05))
            by_arc.axvline(100 * powder.BAND_HALF_WIDTH, color="k", linestyle="--", linewidth=0.8)
            by_arc.set(title=f"{scenario}: at 0 Pa", xlabel="distance from the top line (cm; dashed: the band)",
                       ylabel="fraction wiped", ylim=(-0.05, 1.05))
            for ax in (by_threshold, by_arc):
                ax.legend(fontsize=7, title=label, title_fontsize=7)
    figure.tight_layout()
    write_report(args.out, "bathing_sweeps", figure, report, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
