"""Tests of capsim.learning.network and capsim.train on synthetic datasets (no simulator needed)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_dataset import write_synthetic

from capsim import train
from capsim.learning import dataset
from capsim.learning.network import (
    Estimator,
    HeightBaseline,
    Normalisation,
    load_estimator,
    make_network,
)
from capsim.train import TrainArgs, errors, main, run, split_by_trajectory

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 3-epoch model on a small synthetic dataset, with one extra evaluation set."""
    root = tmp_path_factory.mktemp("train")
    data = write_synthetic(root / "training", locations=("wrist", "shin", "knee"), iterations=30, chunk=10)
    other = write_synthetic(root / "participant1", locations=("forearm",), iterations=8, seed=7)
    args = TrainArgs(data=data, out=root / "model.pt", epochs=3, eval_data=(other,))
    return args, run(args)


def test_tiny_training_beats_predicting_the_mean(trained):
    args, report = trained
    for name in ("validation", "participant1"):
        result = report["evaluations"][name]
        for key, mae in result["estimator"]["mae"].items():
            assert mae < 0.8 * result["mean"]["mae"][key], (name, key)
        assert result["baseline"]["mae"]["p_z_cm"] < result["mean"]["mae"]["p_z_cm"]
    curve = report["training"]["loss_curve"]
    assert len(curve["train_loss"]) == len(curve["val_loss"]) == 3 and curve["val_loss"][-1] < 1.0
    folder = Path(args.out).parent
    saved = json.loads((folder / "model_report.json").read_text())
    assert saved["evaluations"]["validation"]["windows"] == report["training"]["val_windows"]
    table = (folder / "model_report.md").read_text()
    assert "| validation |" in table and "| participant1 |" in table and "MAE p_z cm" in table
    assert (folder / "model_loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_validation_holds_out_whole_trajectories(trained):
    args, report = trained
    data = dataset.load(args.data)
    train, val = split_by_trajectory(data.trajectory, 0.1, seed=0)
    assert len(train) + len(val) == len(data) and report["training"]["val_windows"] == len(val)
    assert not set(data.trajectory[train]) & set(data.trajectory[val])
    assert len(set(data.trajectory[val])) == round(0.1 * len(np.unique(data.trajectory)))
    np.testing.assert_array_equal(split_by_trajectory(data.trajectory, 0.1, seed=0)[1], val)
    assert not np.array_equal(split_by_trajectory(data.trajectory, 0.1, seed=1)[1], val)


def test_checkpoint_round_trip(trained):
    args, _ = trained
    raw = torch.load(args.out, weights_only=True)
    assert raw["config"]["window"] == 50 and raw["config"]["sensor"]["cover"] == "gown"
    assert raw["config"]["label_units"] == ["m", "m", "rad", "rad"]
    estimator = load_estimator(args.out)
    data = dataset.load(args.data)
    windows = data.windows[:64]
    predicted = estimator.predict(windows)
    assert predicted.shape == (64, 4) and predicted.dtype == np.float64
    np.testing.assert_allclose(estimator.predict(windows[0]), predicted[0], atol=1e-6)
    assert estimator.predict(windows.reshape(8, 8, 50, 6)).shape == (8, 8, 4)
    again = load_estimator(args.out)
    np.testing.assert_array_equal(again.predict(windows), predicted)
    assert estimator.baseline.predict(windows).shape == (64,)
    with pytest.raises(ValueError, match="shape"):
        estimator.predict(windows[:, :40])


def test_checkpoint_for_another_window_or_sensor_is_refused(tmp_path):
    norm = Normalisation(np.zeros(6), np.ones(6), np.zeros(4), np.ones(4))
    baseline = HeightBaseline(1.0, 5.0, 500.0, (0.0, 0.15))
    path = tmp_path / "short.pt"
    Estimator(make_network(window=30), norm, {"cover": "gown"}, baseline, window=30).save(path)
    with pytest.raises(ValueError, match="windows of 30 samples, expected 50"):
        load_estimator(path)
    assert load_estimator(path, expect_window=30).window == 30
    with pytest.raises(ValueError, match="cover"):
        load_estimator(path, expect_window=30, expect_sensor={"cover": "wet_cloth"})
    with pytest.raises(ValueError, match="6 electrodes, expected 4"):
        load_estimator(path, expect_window=30, expect_channels=4)
    path.write_bytes(path.read_bytes()[:500])
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_estimator(path)
    with pytest.raises(FileNotFoundError):
        load_estimator(tmp_path / "missing.pt")


def test_same_seed_same_model(tmp_path):
    data = write_synthetic(tmp_path / "data", iterations=8)

    def weights(seed: int, name: str) -> dict:
        run(TrainArgs(data=data, out=tmp_path / name, epochs=2, seed=seed))
        return torch.load(tmp_path / name, weights_only=True)["state_dict"]

    a, b, c = weights(0, "a.pt"), weights(0, "b.pt"), weights(1, "c.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_interrupted_training_resumes_to_the_same_model(tmp_path, monkeypatch):
    data = write_synthetic(tmp_path / "data", iterations=8)
    run(TrainArgs(data=data, out=tmp_path / "whole.pt", epochs=3))
    whole = torch.load(tmp_path / "whole.pt", weights_only=True)
    assert not train.progress_path(tmp_path / "whole.pt").exists()

    save = train.fileio.atomic_write_with
    saved: list[Path] = []

    def save_then_stop(path, write):
        save(path, write)
        saved.append(Path(path))
        if Path(path) == train.progress_path(tmp_path / "resumed.pt") and len(saved) == 2:
            raise KeyboardInterrupt  # killed after its second epoch

    monkeypatch.setattr(train.fileio, "atomic_write_with", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        run(TrainArgs(data=data, out=tmp_path / "resumed.pt", epochs=3))
    monkeypatch.setattr(train.fileio, "atomic_write_with", save)
    assert not (tmp_path / "resumed.pt").exists() and train.progress_path(tmp_path / "resumed.pt").is_file()
    with pytest.raises(ValueError, match="other data or flags"):
        run(TrainArgs(data=data, out=tmp_path / "resumed.pt", epochs=3, seed=1))
    report = run(TrainArgs(data=data, out=tmp_path / "resumed.pt", epochs=3))
    resumed = torch.load(tmp_path / "resumed.pt", weights_only=True)
    assert report["training"]["resumed_after_epoch"] == 2
    assert all(torch.equal(whole["state_dict"][k], resumed["state_dict"][k]) for k in whole["state_dict"])
    assert not train.progress_path(tmp_path / "resumed.pt").exists()


def test_augmentation_is_seeded_and_off_by_default(tmp_path):
    data = write_synthetic(tmp_path / "data", iterations=8)

    def weights(name: str, **augment) -> dict:
        run(TrainArgs(data=data, out=tmp_path / name, epochs=2, **augment))
        return torch.load(tmp_path / name, weights_only=True)["state_dict"]

    plain, a, b = weights("plain.pt"), weights("a.pt", augment_offset=0.5, augment_noise=1.0), \
        weights("b.pt", augment_offset=0.5, augment_noise=1.0)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], plain[k]) for k in a)
    x = torch.zeros((3, 50 * 6))
    assert torch.equal(train.Augmentation(0.0, 0.0, np.ones(6), 50, 0, torch.device("cpu"))(x), x)
    shifted = train.Augmentation(2.0, 0.0, np.full(6, 4.0), 50, 0, torch.device("cpu"))(x).reshape(3, 50, 6)
    assert torch.all(shifted == shifted[:, :1]) and shifted.std() > 0  # one offset per window and channel
    with pytest.raises(ValueError, match="augment-noise"):
        TrainArgs(data=data, out=tmp_path / "x.pt", augment_noise=-1.0)


def test_baseline_fit_recovers_its_law():
    x = np.linspace(-1.0, 60.0, 400)
    d = 0.8 / (x + 6.0)
    fit = HeightBaseline.fit(x, d, free_space_counts=500.0)
    assert fit.alpha == pytest.approx(0.8, rel=1e-6) and fit.beta == pytest.approx(6.0, rel=1e-6)
    windows = np.full((3, 50, 6), 500.0)
    windows[:, :, [1, 4]] += np.array([0.0, 10.0, 30.0])[:, None, None]
    np.testing.assert_allclose(fit.predict(windows), 0.8 / (np.array([0.0, 10.0, 30.0]) + 6.0))
    far = np.full((50, 6), 400.0)  # far below free space: clipped to the fitted heights
    assert fit.predict(far) == pytest.approx(d.max())


def test_errors_are_in_centimetres_and_degrees():
    truth = np.zeros((4, 4))
    predicted = truth + [0.01, -0.02, math.radians(1.0), 0.0]
    result = errors(predicted, truth)
    assert result["mae"] == pytest.approx({"p_y_cm": 1.0, "p_z_cm": 2.0, "theta_y_deg": 1.0, "theta_z_deg": 0.0})
    assert result["rmse"]["p_z_cm"] == pytest.approx(2.0)


def one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("python -m capsim.train: error: ")
    return lines[0]


def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys):
    out = str(tmp_path / "m.pt")
    assert main(["--data", str(tmp_path / "nowhere"), "--out", out]) == 2
    assert "does not exist" in one_error_line(capsys)
    data = write_synthetic(tmp_path / "data", iterations=4)
    assert main(["--data", str(data), "--out", out, "--epochs", "0"]) == 2
    assert "--epochs must be at least 1" in one_error_line(capsys)
    assert main(["--data", str(data), "--out", out, "--val-fraction", "1.5"]) == 2
    one_error_line(capsys)
    if not torch.cuda.is_available():
        assert main(["--data", str(data), "--out", out, "--device", "cuda"]) == 2
        assert "CUDA" in one_error_line(capsys)
    (data / "wrist" / "000000-000004.npz").write_bytes(b"truncated")
    assert main(["--data", str(data), "--out", out]) == 2
    assert "corrupt dataset file" in one_error_line(capsys)
    with pytest.raises(SystemExit) as exit_info:
        main(["--data", str(data)])  # --out missing: the parser's own error
    assert exit_info.value.code == 2
    assert "--out" in capsys.readouterr().err.strip()
    assert not (tmp_path / "m.pt").exists()


def test_command_line_exit_status(tmp_path):
    result = subprocess.run([sys.executable, "-m", "capsim.train", "--data", str(tmp_path / "none"), "--out",
                             str(tmp_path / "m.pt")], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "error:" in result.stderr


def test_eval_data_with_another_sensor_is_refused(tmp_path, capsys):
    data = write_synthetic(tmp_path / "data", iterations=4)
    wet = write_synthetic(tmp_path / "wet", iterations=4, cover="wet_cloth")
    assert main(["--data", str(data), "--out", str(tmp_path / "m.pt"), "--eval-data", str(wet)]) == 2
    assert "another sensor" in one_error_line(capsys)
