"""Where bathing breaks with a perfect estimate: the washcloth sweeps of experiments/sweeps/ in one report.

Reads the sweep.json of each bathing sweep (run with `python -m capsim.sweep SPEC --out
SWEEPS/NAME`, as `bash experiments/reproduce.sh` does) and writes bathing_sweeps.json,
bathing_sweeps.md (per cloth value and scenario: success, force, the sensor's height, and the
fraction of the visible powder that each wipe threshold of `capsim.world.powder.THRESHOLDS` removes)
and bathing_sweeps.png (fraction removed against the threshold, one line per cloth value) into
--out. The wipe rule is passive, so every trial reports all thresholds at once.

Beside the measurements it states the bounds the setpoint itself puts on the wipe: with the
sensor exactly at the paper's y_desired p_z = 1 cm over the crown of the limb, a cloth of
thickness t and modulus E is compressed by t - 1 cm and presses E (t - 1 cm) / t at most
(`setpoint_pressure`), and it reaches the skin only where the limb falls by less than t - 1 cm
below the crown under the flat plate (`reach_half_width`). Pressing harder does not reach the
band's edges either: with the cloth at its stop (half its thickness) over the crown, it presses
the wipe threshold p* only where it is still compressed by p* t / E, i.e. where the limb falls by
less than t / 2 - p* t / E below the crown (`stop_reach_half_width`), whatever the estimate, the
setpoint or the force.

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
from capsim.world import human, powder, robot, washcloth  # noqa: E402

SWEEPS = {
    "bathing_cloth_thickness": ("cloth_thickness", "cloth thickness (mm)", 1e3),
    "bathing_cloth_modulus": ("cloth_modulus", "compressive modulus (kPa)", 1e-3),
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


def stop_reach_half_width(radius: float, thickness: float = washcloth.THICKNESS,
                          modulus: float = washcloth.COMPRESSIVE_MODULUS, threshold: float = powder.MIN_PRESSURE) -> float:
    """Arc (m) either side of the top line within which the linear cloth presses at least
    `threshold` (Pa) under a flat plate pressed as far as the cloth goes (its stop, half its
    thickness, at the crown): R (1 - cos(s / R)) <= t / 2 - threshold t / E; 0 where the stop
    itself is short of the threshold's compression."""
    return _arc_within(radius, 0.5 * thickness - threshold * thickness / modulus)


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
                         "force_stops": r["force_stops"], "fault_stops": r["faults_detected"],
                         "progress_cm": r["progress_cm"], "mean_force_n": r["mean_force_n"],
                         "max_force_n": r["max_force_n"], "mean_height_cm": r["mean_height_cm"],
                         "removed_at_pa": _ordered(r["powder_removed_at_pa"]),
                         "centre_removed_at_pa": _ordered(r["powder_centre_removed_at_pa"]),
                         "setpoint_pressure_pa": setpoint_pressure(thickness, modulus),
                         "reach_half_width_m": [reach_half_width(radius, thickness) for radius in radii],
                         "stop_reach_half_width_m": [stop_reach_half_width(radius, thickness, modulus) for radius in radii]})
    return sorted(rows, key=lambda r: (r["scenario"], r["value"]))


def _table(rows: list[dict], label: str, scale: float | None) -> list[str]:
    thresholds = list(rows[0]["removed_at_pa"])
    lines = [f"| {label} | scenario | success | force / fault stops | progress cm | mean / max force N | mean p_z cm | "
             "setpoint bound Pa | reach bound mm | stop bound mm | "
             + " | ".join(f"removed @{t} Pa (band / centre)" for t in thresholds) + " |",
             "|" + "---|" * (10 + len(thresholds))]
    for r in rows:
        lines.append(f"| {_label(r['value'], scale)} | {r['scenario']} | {r['successes']}/{r['trials']} | "
                     f"{r['force_stops']} / {r['fault_stops']} | {r['progress_cm']:.0f} | "
                     f"{r['mean_force_n']:.2f} / {r['max_force_n']:.2f} | {r['mean_height_cm']:.2f} | "
                     f"{r['setpoint_pressure_pa']:.0f} | "
                     + "-".join(f"{1e3 * w:.0f}" for w in r["reach_half_width_m"]) + " | "
                     + "-".join(f"{1e3 * w:.0f}" for w in r["stop_reach_half_width_m"]) + " | "
                     + " | ".join(f"{r['removed_at_pa'][t]:.2f} / {r['centre_removed_at_pa'][t]:.2f}" for t in thresholds)
                     + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = arguments(__doc__.splitlines()[0], argv)

    report = {"default_wipe_pressure_pa": powder.MIN_PRESSURE,
              "default_setpoint_pressure_pa": setpoint_pressure(), "sweeps": {}}
    md = ["# Bathing sweeps (ground-truth estimate)", "",
          f"Each sweep varies one world parameter with the rest at its default (thickness "
          f"{1e3 * washcloth.THICKNESS:g} mm, modulus {washcloth.COMPRESSIVE_MODULUS / 1e3:g} kPa; capsim.world.washcloth; "
          f"the arm's joint gains '{robot.DEFAULT_GAINS}', capsim.world.robot.ARM_GAINS), "
          "1 trial per participant and value; 'progress' is the mean distance travelled along the limb. "
          "Success needs every visible particle wiped at the default threshold "
          f"({powder.MIN_PRESSURE:.0f} Pa, 5 mmHg); the 'removed @' columns are the mean fraction the same trials "
          f"remove under each threshold, of the visible band ({100 * powder.BAND_HALF_WIDTH:g} cm either side of the "
          f"top line) and of its centre ({100 * powder.CENTRE_HALF_WIDTH:g} cm either side); at 0 Pa, what the cloth "
          "touched while sliding. 'setpoint bound' is E (t - 1 cm) / t, the most the cloth presses with the sensor "
          "exactly at the paper's p_z = 1 cm; 'reach bound' is how far either side of the top line the "
          "uncompressed cloth reaches then under the flat plate (R (1 - cos(s / R)) <= t - 1 cm), for the smallest "
          "and the largest radius of the powdered segments over the participants, against the band's "
          f"{1e3 * powder.BAND_HALF_WIDTH:g} mm; 'stop bound' is how far the cloth presses at least the default "
          "threshold with the plate pressed until the cloth at the crown reaches its stop (half its thickness), "
          "whatever the estimate or the force: R (1 - cos(s / R)) <= t / 2 - p* t / E.", ""]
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
    figure, axes = plt.subplots(len(names), len(scenarios), figsize=(4.6 * len(scenarios), 3.4 * len(names)),
                                squeeze=False)
    for row_axes, name in zip(axes, names):
        axis, label, scale = SWEEPS[name]
        for ax, scenario in zip(row_axes, scenarios):
            for r in (r for r in report["sweeps"][name]["rows"] if r["scenario"] == scenario):
                thresholds = [float(t) for t in r["removed_at_pa"]]
                line, = ax.plot(thresholds, list(r["removed_at_pa"].values()), marker="o", label=_label(r["value"], scale))
                ax.plot(thresholds, list(r["centre_removed_at_pa"].values()), linestyle=":", color=line.get_color())
            ax.axvline(powder.MIN_PRESSURE, color="k", linestyle="--", linewidth=0.8)
            ax.set(title=f"{scenario}: {label}\n(solid: the band, dotted: its centre)", xlabel="wipe threshold (Pa)",
                   ylabel="fraction of powder removed",
                   ylim=(-0.05, 1.05))
            ax.legend(fontsize=7, title=label, title_fontsize=7)
    figure.tight_layout()
    write_report(args.out, "bathing_sweeps", figure, report, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
