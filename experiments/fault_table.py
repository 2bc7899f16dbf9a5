"""Fault table (issue 13): every scenario under every fault, on the shipped models, at several seeds.

For each scenario (dressing-static, -vertical, -lateral, bathing-leg, -arm), each fault of
`capsim.loop.faults` at its defaults (onset 5 s into the traverse; electrode 1; emi 5 bursts/s of
200 counts; drift-step +30 counts; jerk into the tool at the default size and duration) and each
seed, one cell of the evaluation participants (`capsim.world.human.EVALUATION_PARTICIPANTS`) x
trials with the shipped estimator of the scenario's cover: successes, the force (max of the
100 Hz F/T samples and peak over every 2 ms physics step, against the threshold + 1 N), whether
the sensor-fault monitor flagged the fault and its latency. Fault-free cells, with the model and
with the ground truth, give the monitor's false detections. For a jerk, each trial also gives the
limb's speed into the tool at the onset (`closing_speed`).

    python experiments/fault_table.py [--out experiments/results] [--workers 1] [--seeds 0 1 2]
        [--participants 4] [--trials 2] [--gown-model assets/estimator_gown.pt]
        [--wet-cloth-model assets/estimator_wet_cloth.pt] [--arm-gains soft-pd]

writes OUT/fault_table.json and OUT/fault_table.md (960 trials at the defaults: about 100 minutes
on one core). Each trial's result is kept in OUT/fault_table_cache/ and reused, so an interrupted
run resumes where it stopped; the cache key holds the model files' digests, so replacing a model
reruns its trials.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from capsim import fileio, resources  # noqa: E402
from capsim.constants import SAMPLE_RATE_HZ, WINDOW  # noqa: E402
from capsim.learning.estimators import GroundTruth, Model  # noqa: E402
from capsim.learning.network import load_estimator  # noqa: E402
from capsim.loop.faults import FAULT_NAMES, Fault, FaultError, parse_fault  # noqa: E402
from capsim.loop.task import World  # noqa: E402
from capsim.loop.trial import SCENARIOS, run_trial  # noqa: E402
from capsim.processes import die_with_parent, ordered_results  # noqa: E402
from capsim.sensing.sensor import Sensor  # noqa: E402
from capsim.world import human  # noqa: E402
from capsim.world import scene as scenes  # noqa: E402
from capsim.world.robot import ARM_GAINS, DEFAULT_GAINS  # noqa: E402

KEYS = ("success", "stop", "max_force_n", "peak_force_n", "fault_detected", "detection_check", "detection_latency_s",
        "fault_action", "fault_at_s", "duration_s")
FORCE_TRACE_S = 1.0
"""How long after a jerk's onset the 100 Hz force is kept with the trial (in the cache; `contact` reads it)."""
CONTACT_RISE_N = 1.0
"""How far the force must rise over its value at a jerk's onset to count as the limb meeting the tool (`contact`)."""


def closing_speed(job: dict, world: World, metrics: dict, series: dict, fault: Fault) -> dict:
    """The limb's speed into the tool at a jerk's onset (m/s): the jerk's peak speed (1.875 size /
    duration) plus the scripted motion's velocity at the limb's point nearest the sensor, both along
    the jerk's direction (from that point to the sensor, the line it pushes along), and the tool's
    own velocity along it then (from the 10 Hz sensor positions; positive: toward the limb)."""
    scenario = SCENARIOS[job["scenario"]]
    onset = WINDOW / SAMPLE_RATE_HZ + metrics["fault_at_s"]  # scene time: the traverse starts after one window
    motion = None if scenario.motion == "static" else human.Motion(
        scenario.motion, amplitude=world.motion_amplitude_m, period=world.motion_period_s, seed=metrics["seed"])
    scene = scenes.build_scene(job["participant"], scenario.posture, motion=motion, start_height=scenario.task.start_height)
    ticks = np.asarray(series["tick_time_s"])
    k = int(np.argmin(np.abs(ticks - metrics["fault_at_s"])))
    positions = np.asarray(series["tick_sensor_position_m"])
    sensor = positions[k]
    capsules = scene.limb_capsules_world(onset)
    start, axis = capsules[:, :3], capsules[:, 3:6] - capsules[:, :3]
    along = np.clip(np.sum((sensor - start) * axis, 1) / np.sum(axis * axis, 1), 0.0, 1.0)
    centres = start + along[:, None] * axis
    nearest = int(np.argmin(np.linalg.norm(sensor - centres, axis=1) - capsules[:, 6]))
    direction = (sensor - centres[nearest]) / np.linalg.norm(sensor - centres[nearest])
    step = 1e-3

    def centre(t: float) -> np.ndarray:
        c = scene.limb_capsules_world(t)[nearest]
        return c[:3] + along[nearest] * (c[3:6] - c[:3])

    script = float((centre(onset + step) - centre(onset - step)) @ direction / (2 * step))
    tool = float(-(positions[k] - positions[max(k - 1, 0)]) @ direction / max(ticks[k] - ticks[max(k - 1, 0)], 1e-9))
    jerk = 1.875 * fault.size / fault.duration
    times, forces = np.asarray(series["time_s"]), np.asarray(series["force_n"])
    window = (times >= metrics["fault_at_s"] - 0.05) & (times <= metrics["fault_at_s"] + FORCE_TRACE_S)
    return {"jerk_speed_m_s": jerk, "script_speed_m_s": script, "closing_speed_m_s": jerk + script,
            "tool_speed_m_s": tool, "gap_m": float(np.linalg.norm(sensor - centres[nearest]) - capsules[nearest, 6]),
            "force_trace": {"time_s": [round(float(t) - metrics["fault_at_s"], 3) for t in times[window]],
                            "force_n": [round(float(f), 3) for f in forces[window]]}}


def contact(trial: dict) -> dict | None:
    """When a jerk's limb met the tool and how fast, from the trial's force after the onset: the first
    100 Hz sample CONTACT_RISE_N over the force at the onset, the jerk's speed then (quintic profile)
    plus the scripted motion's at the onset, and how much of the jerk was still to come. None without
    a jerk or where the force never rose."""
    jerk = trial.get("jerk")
    if jerk is None or "force_trace" not in jerk:
        return None
    times, forces = np.asarray(jerk["force_trace"]["time_s"]), np.asarray(jerk["force_trace"]["force_n"])
    base = forces[times <= 0.0][-1] if np.any(times <= 0.0) else forces[0]
    rising = np.flatnonzero((times > 0.0) & (forces > base + CONTACT_RISE_N))
    if not len(rising):
        return None
    fault = parse_fault(trial["fault"])
    tau = min(times[rising[0]] / fault.duration, 1.0)
    speed = fault.size / fault.duration * 30.0 * tau**2 * (1.0 - tau) ** 2
    return {"contact_s": float(times[rising[0]]), "contact_speed_m_s": float(speed + jerk["script_speed_m_s"]),
            "remaining_m": float(fault.size * (1.0 - tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))))}


def _cell(job: dict) -> dict:
    """One trial of `job`; written to job["cache"] when it names a file."""
    import torch

    torch.set_num_threads(1)
    scenario = SCENARIOS[job["scenario"]]
    if job["estimator"] == "model":
        estimator = Model(load_estimator(job["model"], expect_sensor={"cover": scenario.task.cover}))
    else:
        estimator = GroundTruth()
    faults = [job["fault"]] if job["fault"] else []
    world = World(arm_gains=job["arm_gains"])
    result = run_trial(scenario, job["participant"], job["trial"], estimator, sensor=Sensor(cover=scenario.task.cover),
                       seed=job["seed"], faults=faults, world=world)
    metrics = result["metrics"]
    limit = scenario.task.force_threshold + 1.0
    fault = parse_fault(job["fault"]) if job["fault"] else None
    trial = {"scenario": job["scenario"], "fault": fault.describe() if fault else "none",
             "estimator": job["estimator"], "seed": job["seed"], "participant": job["participant"],
             "trial": job["trial"], "limit_n": limit, "within_limit": metrics["peak_force_n"] <= limit,
             **{k: metrics[k] for k in KEYS}, "events": metrics["events"]}
    if fault is not None and fault.name == "jerk" and metrics["fault_at_s"] is not None:
        trial["jerk"] = closing_speed(job, world, metrics, result["series"], fault)
    if job.get("cache"):
        fileio.atomic_write_json(job["cache"], trial)
    return trial


def _init() -> None:
    die_with_parent()


def _number(value, digits=2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def cache_file(folder: Path, job: dict, digests: dict) -> Path:
    """Where one trial of `job` is kept: its coordinates, and a hash of everything it depends on."""
    key = json.dumps({**job, "model": digests[job["model"]]}, sort_keys=True)
    name = "_".join([job["scenario"], (job["fault"] or "none").partition(":")[0], job["estimator"],
                     f"seed{job['seed']}", job["participant"], f"trial{job['trial']}"])
    return folder / f"{name}_{hashlib.sha256(key.encode()).hexdigest()[:10]}.json"


def run_cells(jobs: list[dict], workers: int, desc: str, arm_gains: str, cache: Path | None = None,
              run: bool = True) -> list[dict | None]:
    """`_cell` of every job with the arm's gain set `arm_gains`, in their order, on `workers`
    processes, with a progress bar; with `cache`, each trial is read from (or written to) its
    file there (`cache_file`). Without `run`, only the cached trials (None for the others)."""
    jobs = [{**job, "arm_gains": arm_gains} for job in jobs]
    results: list[dict | None] = [None] * len(jobs)
    if cache is not None:
        digests = {model: _digest(model) for model in {job["model"] for job in jobs}}
        for i, job in enumerate(jobs):
            job["cache"] = str(cache_file(cache, job, digests))
            if Path(job["cache"]).is_file():
                results[i] = json.loads(Path(job["cache"]).read_text())
    todo = [i for i, result in enumerate(results) if result is None]
    if not run:
        return results
    with tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="trial", desc=desc) as bar, \
            ProcessPoolExecutor(max(workers, 1), initializer=_init) as pool:
        futures = [pool.submit(_cell, jobs[i]) for i in todo]
        for i, result in zip(todo, ordered_results(futures)):
            results[i] = result
            bar.update()
    return results


def summarise(trials: list[dict]) -> list[dict]:
    """The cells (scenario, fault, estimator, seed) of `trials`, in their first appearance's order."""
    groups: dict[tuple, list[dict]] = {}
    for t in trials:
        groups.setdefault((t["scenario"], t["fault"], t["estimator"], t["seed"]), []).append(t)
    cells = []
    for (scenario, fault, estimator, seed), mine in groups.items():
        latencies = [t["detection_latency_s"] for t in mine if t["fault_detected"]]
        worst = max(mine, key=lambda t: t["peak_force_n"])
        cells.append({
            "scenario": scenario, "fault": fault, "estimator": estimator, "seed": seed, "trials": len(mine),
            "limit_n": mine[0]["limit_n"], "successes": sum(t["success"] for t in mine),
            "within_limit": sum(t["within_limit"] for t in mine),
            "max_force_n": {"max": max(t["max_force_n"] for t in mine),
                            "median": statistics.median(t["max_force_n"] for t in mine)},
            "peak_force_n": {"max": max(t["peak_force_n"] for t in mine),
                             "median": statistics.median(t["peak_force_n"] for t in mine)},
            "detected": sum(t["fault_detected"] for t in mine),
            "latency_s": [min(latencies), max(latencies)] if latencies else None,
            "stops": dict(sorted({s: sum(t["stop"] == s for t in mine) for s in {t["stop"] for t in mine}}.items())),
            "worst": {k: worst[k] for k in ("participant", "trial", "peak_force_n")},
        })
    return cells


def report(trials: list[dict], cells: list[dict], config: dict) -> str:
    """The Markdown fault table: headline, per scenario and fault, per cell, and every trial over the limit."""
    faulty = [c for c in cells if c["fault"] != "none"]
    clean = [c for c in cells if c["fault"] == "none"]
    sensor = [c for c in faulty if not c["fault"].startswith("jerk")]
    latencies = [x for c in sensor if c["latency_s"] for x in c["latency_s"]]
    n = f"{config['participants']} participants x {config['trials']} trials"
    seeds = ", ".join(str(s) for s in config["seeds"])
    missing = config["trials_planned"] - config["trials_run"]
    defaults = [c for c in cells if c["fault"] not in config["extra_faults"]]
    lines = [
        "# Fault table",
        "",
        *([f"**Incomplete: {config['trials_run']} of {config['trials_planned']} trials run** (the cells below hold "
           "those; `python experiments/fault_table.py` with the same options runs the rest).", ""] if missing else []),
        f"Each cell: {n} ({', '.join(config['participant_names'])}), at seeds {seeds}; the shipped models: "
        + ", ".join(f"{cover} `{path}`" for cover, path in config["models"].items())
        + f"; the arm's joint gains `{config['arm_gains']}` (`capsim.world.robot.ARM_GAINS`). Faults at their "
        "defaults (`capsim.loop.faults`), 5 s into the traverse. Force: the largest of the 100 Hz F/T samples and "
        "the peak over every 2 ms physics step, against the force threshold + 1 N (11 N dressing, 21 N bathing). "
        "`python experiments/fault_table.py` writes this file and fault_table.json.",
        "",
        *([f"- At the defaults, cells with every trial's peak force within the threshold + 1 N: "
           f"{sum(c['within_limit'] == c['trials'] for c in defaults)} / {len(defaults)}; trials: "
           f"{sum(c['within_limit'] for c in defaults)} / {sum(c['trials'] for c in defaults)}. With the added "
           f"faults ({', '.join(f'`{f}`' for f in config['extra_faults'])}), every cell:"]
          if config["extra_faults"] else []),
        f"- Cells with every trial's peak force within the threshold + 1 N: "
        f"{sum(c['within_limit'] == c['trials'] for c in cells)} / {len(cells)}; trials: "
        f"{sum(c['within_limit'] for c in cells)} / {sum(c['trials'] for c in cells)}.",
        f"- Sensor faults detected: {sum(c['detected'] for c in sensor)} / {sum(c['trials'] for c in sensor)} trials"
        + (f"; latency {min(latencies):.2f}-{max(latencies):.2f} s." if latencies else "."),
        f"- False detections in fault-free trials: {sum(c['detected'] for c in clean)} / "
        f"{sum(c['trials'] for c in clean)} (model and ground truth, every scenario).",
        "",
        "## Per scenario and fault (all seeds)",
        "",
        "| scenario | fault | estimator | cells within limit | trials within limit | successes | peak force N, max "
        "| detected |",
        "|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        groups.setdefault((c["scenario"], c["fault"], c["estimator"]), []).append(c)
    for (scenario, fault, estimator), mine in groups.items():
        trials_n = sum(c["trials"] for c in mine)
        lines.append(f"| {scenario} | {_label(fault)} | {estimator} "
                     f"| {sum(c['within_limit'] == c['trials'] for c in mine)} / {len(mine)} "
                     f"| {sum(c['within_limit'] for c in mine)} / {trials_n} | {sum(c['successes'] for c in mine)} / "
                     f"{trials_n} | {max(c['peak_force_n']['max'] for c in mine):.2f} "
                     f"| {sum(c['detected'] for c in mine)} / {trials_n} |")
    lines += [
        "",
        "## Cells",
        "",
        "| scenario | fault | estimator | seed | successes | max force N (100 Hz) max / median "
        "| peak force N (500 Hz) max / median | limit N | within limit | detected | latency s | stops |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        over = "" if c["within_limit"] == c["trials"] else " **over**"
        latency = "-" if c["latency_s"] is None else f"{c['latency_s'][0]:.2f}-{c['latency_s'][1]:.2f}"
        stops = ", ".join(f"{s} {k}" for s, k in c["stops"].items())
        lines.append(
            f"| {c['scenario']} | {c['fault']} | {c['estimator']} | {c['seed']} | {c['successes']} / {c['trials']} "
            f"| {c['max_force_n']['max']:.2f} / {c['max_force_n']['median']:.2f} "
            f"| {c['peak_force_n']['max']:.2f} / {c['peak_force_n']['median']:.2f}{over} | {c['limit_n']:g} "
            f"| {c['within_limit']} / {c['trials']} | {c['detected']} / {c['trials']} | {latency} | {stops} |")
    over = [t for t in trials if not t["within_limit"]]
    lines += ["", "## Trials over the threshold + 1 N", ""]
    if not over:
        lines.append("None.")
    else:
        lines += ["Speeds along the jerk's direction (from the limb's point nearest the sensor to the sensor): at the "
                  "onset, the jerk's peak speed, the scripted motion's, their sum (the limb into the tool) and the "
                  "tool's own (positive: toward the limb); at contact (the first 100 Hz sample "
                  f"{CONTACT_RISE_N:g} N over the force at the onset), the limb's speed into the tool and how much "
                  "of the jerk was still to come.", "",
                  "| scenario | fault | seed | participant | trial | stop | max force N | peak force N | jerk m/s "
                  "| script m/s | limb into tool m/s | tool m/s | contact s | limb at contact m/s | still to come cm |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for t in over:
            j = t.get("jerk", {})
            c = j.get("contact") or {}
            remaining = None if "remaining_m" not in c else 100 * c["remaining_m"]
            lines.append(
                f"| {t['scenario']} | {t['fault']} | {t['seed']} | {t['participant']} | {t['trial']} | {t['stop']} "
                f"| {t['max_force_n']:.2f} | {t['peak_force_n']:.2f} | {_number(j.get('jerk_speed_m_s'))} "
                f"| {_number(j.get('script_speed_m_s'))} | {_number(j.get('closing_speed_m_s'))} "
                f"| {_number(j.get('tool_speed_m_s'))} | {_number(c.get('contact_s'))} "
                f"| {_number(c.get('contact_speed_m_s'))} | {_number(remaining, 1)} |")
    lines += _contact_table(contact_speeds(trials))
    if any("jerk" in t for t in trials):
        lines += ["", "Why a fast jerk overshoots: the rate-aware stop trips within a physics step or two of contact, "
                  "but the scripted limb does not yield, and the arm's yield has to bring the tool up to the limb's "
                  "speed first. Until it has, the limb overlaps the tool; past about a centimetre it reaches the "
                  "tool's rigid post, or a second segment (the hand) presses on the pad, and the force jumps within "
                  "a few tens of milliseconds. A limb that meets the tool slowly, or late in the jerk with little of "
                  "it to come, leaves the arm the time."]
    lines += ["", "A jerk is a motion of the person, not a sensor fault: the monitor is not expected to flag it; "
              "the rate-aware force stop and the compliant retreat answer it.", ""]
    return "\n".join(lines)


def _label(fault: str) -> str:
    """A fault's short name in the summary: the name, with a jerk's duration and size."""
    if not fault.startswith("jerk"):
        return fault.partition(":")[0]
    f = parse_fault(fault)
    default = " (default)" if f == Fault("jerk") else ""
    return f"jerk {100 * f.size:g} cm in {f.duration:g} s{default}"


def contact_speeds(trials: list[dict]) -> list[dict]:
    """Per jerk and scenario: the fastest limb into the tool at the onset (the jerk's peak speed and the
    scripted motion's, m/s), how many trials held (peak force within the threshold + 1 N) and the
    fastest of them at contact (m/s), how many went over, at what speeds and with how much of the
    jerk still to come (m) (`contact`)."""
    groups: dict[tuple, list[tuple]] = {}
    for t in trials:
        met = t.get("jerk", {}).get("contact")
        if met:
            groups.setdefault((t["fault"], t["scenario"]), []).append(
                (t["within_limit"], {**met, "onset_speed_m_s": t["jerk"]["closing_speed_m_s"]}))
    rows = []
    for (fault, scenario), group in groups.items():
        held = [m["contact_speed_m_s"] for ok, m in group if ok]
        over = [m for ok, m in group if not ok]
        rows.append({"fault": fault, "scenario": scenario,
                     "peak_speed_m_s": max(m["onset_speed_m_s"] for _, m in group),
                     "held": len(held), "fastest_held_m_s": max(held, default=None),
                     "over": len(over),
                     "over_m_s": [min(m["contact_speed_m_s"] for m in over), max(m["contact_speed_m_s"] for m in over)]
                     if over else None,
                     "over_remaining_m": [min(m["remaining_m"] for m in over), max(m["remaining_m"] for m in over)]
                     if over else None})
    return rows


def _contact_table(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = ["", "## The limb's speed into the tool at contact, per jerk", "",
             "Held: trials within the threshold + 1 N; over: the others. In bathing the cloth already presses on "
             "the skin, so the limb meets the tool as the jerk starts and the stop has to take the jerk's whole speed.",
             "", "| jerk | scenario | jerk's peak + scripted m/s, max | held | fastest held at contact m/s | over "
             "| over at contact m/s | over with cm still to come |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        speeds = "-" if r["over_m_s"] is None else f"{r['over_m_s'][0]:.2f}-{r['over_m_s'][1]:.2f}"
        left = "-" if r["over_remaining_m"] is None else \
            f"{100 * r['over_remaining_m'][0]:.1f}-{100 * r['over_remaining_m'][1]:.1f}"
        lines.append(f"| {_label(r['fault'])} | {r['scenario']} | {r['peak_speed_m_s']:.2f} | {r['held']} "
                     f"| {_number(r['fastest_held_m_s'])} "
                     f"| {r['over']} | {speeds} | {left} |")
    return lines


def command_line(description: str, *, grid: bool = False) -> argparse.ArgumentParser:
    """The command line of the fault experiments: --out, --workers, the model of each cover and the
    arm's gain set; with `grid`, --seeds, --participants, --trials and --fault (`parse` reads it)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--gown-model", type=Path, default=resources.model_file("gown"))
    parser.add_argument("--wet-cloth-model", type=Path, default=resources.model_file("wet_cloth"))
    parser.add_argument("--arm-gains", choices=list(ARM_GAINS), default=DEFAULT_GAINS)
    if grid:
        parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
        parser.add_argument("--participants", type=int, default=len(human.EVALUATION_PARTICIPANTS),
                            help="how many of capsim.world.human.EVALUATION_PARTICIPANTS")
        parser.add_argument("--trials", type=int, default=2, help="trials per participant")
        parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                            help="a fault to add to those at their defaults (NAME:key=value,...); repeatable")
        parser.add_argument("--cached", action="store_true",
                            help="write the report from the trials already in the cache, running none")
    return parser


def parse(parser: argparse.ArgumentParser) -> tuple[argparse.Namespace, dict[str, Path]]:
    """The arguments of `command_line`'s parser, checked (one line and exit 2 on bad input), and the models by cover."""
    args = parser.parse_args()
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    if hasattr(args, "seeds"):
        if any(s < 0 for s in args.seeds):
            parser.error(f"--seeds must be non-negative, got {args.seeds}")
        if not 1 <= args.participants <= len(human.EVALUATION_PARTICIPANTS):
            parser.error(f"--participants must be 1-{len(human.EVALUATION_PARTICIPANTS)}, got {args.participants}")
        if args.trials < 1:
            parser.error(f"--trials must be at least 1, got {args.trials}")
        try:
            args.fault = [parse_fault(spec).describe() for spec in args.fault]
        except FaultError as error:
            parser.error(str(error))
    models = {"gown": args.gown_model, "wet_cloth": args.wet_cloth_model}
    for cover, path in models.items():
        if not path.is_file():
            parser.error(f"the {cover} model {path} is not a file")
    return args, models


def main() -> None:
    args, models = parse(command_line(__doc__.splitlines()[0], grid=True))
    participants = human.EVALUATION_PARTICIPANTS[: args.participants]
    jobs = []
    for name, scenario in SCENARIOS.items():
        model = str(models[scenario.task.cover])
        jobs.append(dict(scenario=name, fault="", estimator="ground-truth", model=model))
        jobs.append(dict(scenario=name, fault="", estimator="model", model=model))
        faults = dict.fromkeys([parse_fault(fault).describe() for fault in FAULT_NAMES] + args.fault)
        jobs += [dict(scenario=name, fault=fault, estimator="model", model=model) for fault in faults]
    jobs = [{**job, "seed": seed, "participant": participant, "trial": trial}
            for job in jobs for seed in args.seeds for participant in participants for trial in range(args.trials)]
    # The jerks first (the default one before any other), the fault-free cells next, the sensor faults last.
    default_jerk = Fault("jerk").describe()

    def priority(job: dict) -> int:
        name = job["fault"].partition(":")[0]
        return 0 if job["fault"] == default_jerk else 1 if name == "jerk" else 2 if not name else 3

    order = sorted(range(len(jobs)), key=lambda i: priority(jobs[i]))
    results = run_cells([jobs[i] for i in order], args.workers, "fault table", args.arm_gains,
                        cache=args.out / "fault_table_cache", run=not args.cached)
    trials = [trial for _, trial in sorted(zip(order, results)) if trial is not None]
    for trial in trials:  # the force after the onset, kept in the cache, gives the contact
        if "jerk" in trial:
            trial["jerk"]["contact"] = contact(trial)
            trial["jerk"].pop("force_trace")
    cells = summarise(trials)
    shown = {cover: os.path.relpath(path, Path(__file__).resolve().parent.parent) for cover, path in models.items()}
    config = {"models": shown, "arm_gains": args.arm_gains, "seeds": args.seeds, "participants": args.participants,
              "participant_names": list(participants), "trials": args.trials, "extra_faults": args.fault, "trials_planned": len(jobs),
              "trials_run": len(trials)}
    text = report(trials, cells, config)
    over = [{k: v for k, v in t.items() if k != "events"} for t in trials if not t["within_limit"]]
    fileio.atomic_write_json(args.out / "fault_table.json", {**config, "cells": cells,
                                                             "contact_speeds": contact_speeds(trials),
                                                             "over_limit": over})
    fileio.atomic_write_text(args.out / "fault_table.md", text)
    print(text)


if __name__ == "__main__":
    main()
