"""Closed-loop trials: success with the ground truth, the sleeve failing, determinism, outputs, bad input."""

import hashlib
import json

import numpy as np
import pytest
import torch

from capsim import evaluate, resources
from capsim.learning.estimators import GroundTruth, make_estimator
from capsim.learning.network import (
    Estimator,
    HeightBaseline,
    Normalisation,
    make_network,
)
from capsim.loop import trial
from capsim.sensing.fastpath import surrogate as fastpath
from capsim.sensing.meshing import capsule_sdf
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor
from capsim.study import evaluation
from capsim.world import scene as scenes
from capsim.world import traversal
from capsim.world.powder import BURIED_DEPTH, SPACING, THRESHOLDS, Powder

STATIC = trial.SCENARIOS["dressing-static"]


@pytest.fixture(scope="module")
def ground_truth_trial() -> dict:
    return trial.run_trial(STATIC, "participant1", 0, GroundTruth(), sensor=Sensor(cover="gown"))


def test_dressing_static_succeeds_with_the_ground_truth(ground_truth_trial):
    metrics = ground_truth_trial["metrics"]
    assert metrics["success"] and metrics["stop"] == "end"
    assert not metrics["snagged"] and not metrics["force_stop"]
    assert metrics["progress_cm"] == pytest.approx(metrics["length_cm"], abs=0.2)
    assert 4.0 < metrics["mean_distance_cm"] < 6.0
    assert metrics["mae_p_z_cm"] == 0.0


def test_a_trial_is_a_function_of_its_seed(ground_truth_trial):
    again = trial.run_trial(STATIC, "participant1", 0, GroundTruth(), sensor=Sensor(cover="gown"))
    first, second = dict(ground_truth_trial["metrics"]), dict(again["metrics"])
    first.pop("wall_s"), second.pop("wall_s")
    assert first == second
    assert again["series"] == ground_truth_trial["series"]
    assert trial.trial_seed(0, "dressing-static", "participant1", 0) != trial.trial_seed(
        0, "dressing-static", "participant1", 1
    )


class _Blind:
    """Claims the sensor touches the limb, so the PD law lifts it until the sleeve snags."""

    name = "blind"
    normalisation = None

    def __call__(self, window, truth):
        return np.zeros(4)


def test_the_sleeve_snags_when_the_tool_rises_off_the_arm():
    metrics = trial.run_trial(STATIC, "participant1", 0, _Blind(), sensor=Sensor(cover="gown"))["metrics"]
    assert metrics["stop"] == "snag" and metrics["snagged"]
    assert not metrics["success"]
    assert metrics["min_sleeve_slack_cm"] <= 0.0


def test_results_json_has_the_design_schema_and_recordings(tmp_path):
    args = evaluation.Args(task="dressing", scenarios=("dressing-static",), participants=1, trials=1,
                         estimator="open-loop", out=tmp_path / "out", record=True)
    evaluation.evaluate(args, progress=False)
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    row = results["scenarios"]["dressing-static"]
    assert isinstance(row["trials"], int) and isinstance(row["successes"], int) and row["trials"] == 1
    for key in ("mean_distance_cm", "mean_height_cm", "mean_abs_py_cm", "mean_force_n", "max_force_n"):
        assert key in row
    assert (tmp_path / "out" / "results.md").read_text().count("dressing-static") >= 2
    assert (tmp_path / "out" / "distance.png").stat().st_size > 0
    assert len(json.loads((tmp_path / "out" / "trials.json").read_text())) == 1
    recordings = list((tmp_path / "out" / "recordings").glob("*.rrd"))
    assert [r.name for r in recordings] == ["dressing-static_open-loop_participant1_trial0.rrd"]


def _checkpoint(path, window: int) -> None:
    normalisation = Normalisation(np.zeros(6), np.ones(6), np.zeros(4), np.ones(4))
    baseline = HeightBaseline(1.0, 1.0, 0.0, (0.0, 0.15))
    torch.manual_seed(0)
    Estimator(make_network(window, 6), normalisation, {"cover": "gown"}, baseline, window, 6).save(path)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["swimming"], "unknown task"),
        (["dressing", "--scenario", "bathing-leg"], "unknown dressing scenario"),
        (["dressing", "--model", "{tmp}/missing.pt"], "no checkpoint"),
        (["dressing", "--model", "{tmp}/window40.pt"], "windows of 40 samples"),
        (["dressing", "--participants", "5"], "--participants"),
        (["dressing", "--estimator", "oracle"], "unknown estimator"),
        (["dressing", "--trials", "x"], "invalid int"),
        (["dressing", "--arm-gains", "stiff"], "unknown arm_gains 'stiff'"),
    ],
)
def test_bad_input_is_one_line_and_status_2(argv, message, tmp_path, capsys):
    _checkpoint(tmp_path / "window40.pt", 40)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert evaluate.main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_model_for_the_window_runs(tmp_path):
    _checkpoint(tmp_path / "model.pt", 50)
    estimator = make_estimator("model", model=tmp_path / "model.pt", cover="gown", desired=np.zeros(4))
    assert estimator(np.full((50, 6), 500.0), np.zeros(4)).shape == (4,)
    assert estimator.normalisation is estimator.network.normalisation
    baseline = make_estimator("baseline", model=tmp_path / "model.pt", cover="gown", desired=np.zeros(4))
    assert baseline.normalisation is None
    assert baseline(np.full((50, 6), 500.0), np.zeros(4))[[0, 2, 3]].tolist() == [0.0, 0.0, 0.0]


def test_bathing_traverses_the_leg_pressing_the_cloth_with_a_stand_in_sensor():
    # The gown's fast path stands in (the ground truth ignores readings). Whether the cloth presses
    # hard enough to wipe is the world's result, not the test's: the fraction removed is reported.
    metrics = trial.run_trial(trial.SCENARIOS["bathing-leg"], "participant1", 0, GroundTruth(),
                                 sensor=Sensor(cover="gown"))["metrics"]
    # The leg's traversal ends 1 cm short of its end (the arm holds at its collision margin there
    # until the time limit) or at the end.
    assert metrics["stop"] in ("end", "time") and not metrics["force_stop"]
    assert metrics["progress_cm"] > metrics["length_cm"] - 2.0
    assert 0.5 < metrics["mean_force_n"] < 6.0  # the paper: under 6 N, continuous contact
    assert 0 <= metrics["powder_remaining"] <= metrics["powder_particles"]
    removed = 1.0 - metrics["powder_remaining"] / metrics["powder_particles"]
    assert metrics["powder_fraction_removed"] == pytest.approx(removed)
    # The passive threshold curve: a higher threshold never removes more, 0 Pa is the cloth's reach.
    curve = [metrics["powder_removed_at_pa"][f"{p:g}"] for p in THRESHOLDS]
    assert all(a >= b for a, b in zip(curve, curve[1:]))
    assert curve[THRESHOLDS.index(667.0)] <= metrics["powder_fraction_removed"] + 1e-12


def test_ground_truth_rounds_the_90_degree_elbow_of_the_bathing_arm():
    metrics = trial.run_trial(trial.SCENARIOS["bathing-arm"], "participant1", 0, GroundTruth(),
                                 sensor=Sensor(cover="gown"))["metrics"]
    assert metrics["stop"] == "end" and not metrics["force_stop"]
    assert metrics["progress_cm"] == pytest.approx(metrics["length_cm"], abs=0.2)
    assert 0.5 < metrics["mean_force_n"] < 6.0


def test_no_powder_under_the_skin():
    scene = scenes.build_scene("participant1", "bathing_leg", start_height=0.01)
    powder = Powder(scene)
    capsules = scene.limb_capsules_world()
    assert np.all(capsule_sdf(powder.positions(capsules), capsules) > -BURIED_DEPTH)
    shin = capsules[1]
    grid = round(np.linalg.norm(shin[3:6] - shin[:3]) * traversal.TRAVERSALS["leg"][-1][2] / SPACING) + 1
    assert len(powder) < grid * 5  # the first cm under the thigh's rounded end are left out


@pytest.mark.parametrize("task, cover", [("dressing", "gown"), ("bathing", "wet_cloth")])
def test_shipped_model_runs_the_main_job(task, cover, tmp_path, capsys):
    model = resources.model_file(cover)
    checkpoint = torch.load(model, weights_only=True)
    assert checkpoint["config"]["sensor"]["cover"] == cover
    # The paper's recipe on a collection with the current readout model (README): the gown model 20
    # epochs, its last; the wet-cloth model 10 epochs, the best-validation one kept.
    assert checkpoint["info"]["epochs"] == {"gown": 20, "wet_cloth": 10}[cover]
    if cover == "wet_cloth":
        assert 1 <= checkpoint["info"]["best_epoch"] <= 10
    readout = checkpoint["config"]["sensor"]["readout"]
    assert (readout["drift_std_counts"], readout["gain_drift_std"]) == (
        ReadoutConfig().drift_std_counts, ReadoutConfig().gain_drift_std)
    if cover == "wet_cloth":
        shipped = hashlib.sha256(fastpath.surrogate_path("cloth").read_bytes()).hexdigest()
        assert checkpoint["config"]["sensor"]["fastpath_sha256"] == shipped
    scenario = trial.TASKS[task][0]
    argv = [task, "--scenarios", scenario, "--participants", "1", "--trials", "1", "--out", str(tmp_path)]
    assert evaluate.main(argv) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["scenarios"][scenario]["trials"] == 1
    assert scenario in capsys.readouterr().out


def test_a_run_loads_its_checkpoint_once_and_parses_its_faults_once(tmp_path, monkeypatch):
    """Validation and every trial share one loaded checkpoint and the Fault objects parsed by Args."""
    from capsim.learning import estimators
    from capsim.loop import faults

    _checkpoint(tmp_path / "model.pt", 50)
    loads, parsed = [], []
    real_load, real_parse = estimators.load_estimator, faults.parse_fault
    monkeypatch.setattr(estimators, "load_estimator", lambda *a, **k: loads.append(a[0]) or real_load(*a, **k))
    monkeypatch.setattr(faults, "parse_fault", lambda text: parsed.append(text) or real_parse(text))
    estimators._load.cache_clear()
    args = evaluation.Args(task="dressing", scenarios=("dressing-static",), participants=1, trials=2,
                           model=tmp_path / "model.pt", baselines=True, fault=("dropout:at=0.5",), out=tmp_path / "out")
    results = evaluation.evaluate(args, progress=False)
    assert len(loads) == 1  # model and baseline, validation and 4 trials
    assert [p for p in parsed if isinstance(p, str)] == ["dropout:at=0.5"]
    assert results["config"]["fault"] == ["dropout:electrode=1,at=0.5,size=0"]
    assert json.loads((tmp_path / "out" / "results.json").read_text()) == results
