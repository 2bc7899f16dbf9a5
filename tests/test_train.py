"""Tests of capsim.learning.network, capsim.learning.training and capsim.train on synthetic datasets
(no simulator needed)."""

import errno
import json
import math
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from test_dataset import write_synthetic

from capsim import fileio, resources
from capsim.learning import dataset, network, training
from capsim.learning.network import (
    Estimator,
    HeightBaseline,
    Normalisation,
    load_estimator,
    make_network,
)
from capsim.learning.training import (
    Recipe,
    errors,
    progress_path,
    run_training,
    split_by_trajectory,
)
from capsim.train import TrainArgs, main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 3-epoch model on a small synthetic dataset, with one extra evaluation set."""
    root = tmp_path_factory.mktemp("train")
    data = write_synthetic(root / "training", locations=("wrist", "shin", "knee"), iterations=30, chunk=10)
    other = write_synthetic(root / "participant1", locations=("forearm",), iterations=8, seed=7)
    args = TrainArgs(data=data, out=root / "model.pt", epochs=3, eval_data=(other,))
    return args, run_training(data, args.out, args.recipe(), eval_data=(other,))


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
    with pytest.raises(ValueError, match="not a checkpoint: no zip archive"):
        load_estimator(path)
    with pytest.raises(FileNotFoundError):
        load_estimator(tmp_path / "missing.pt")


def _one_line_refusal(path, match: str) -> str:
    with pytest.raises(ValueError, match=match) as refused:
        load_estimator(path)
    assert "\n" not in str(refused.value)
    return str(refused.value)


@pytest.mark.parametrize("where", [0.1, 0.3, 0.5, 0.7, 0.9, 0.99])
def test_a_damaged_checkpoint_is_refused(trained, tmp_path, where):
    raw = bytearray(Path(trained[0].out).read_bytes())
    start = int(where * (len(raw) - 4096))
    raw[start:start + 4096] = np.random.default_rng(start).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    path = tmp_path / "damaged.pt"
    path.write_bytes(raw)
    _one_line_refusal(path, "damaged")


def test_a_changed_weight_fails_the_checksum(trained, tmp_path):
    checkpoint = torch.load(trained[0].out, weights_only=True)
    checkpoint["state_dict"]["0.weight"][0, 0] += 1e-3
    torch.save(checkpoint, tmp_path / "edited.pt")
    _one_line_refusal(tmp_path / "edited.pt", "do not match the checksum")


def test_files_that_are_no_checkpoint_are_refused_in_one_line(trained, tmp_path, recwarn):
    truncated, text, plain, objects = (tmp_path / name for name in ("t.pt", "text.pt", "plain.pkl", "objects.pt"))
    truncated.write_bytes(Path(trained[0].out).read_bytes()[:100_000])
    text.write_text("weights\n" * 100)
    plain.write_bytes(pickle.dumps({"format": "capsim-estimator/2"}))
    torch.save({"format": "capsim-estimator/2", "when": __import__("datetime").date(2019, 1, 1)}, objects)
    _one_line_refusal(truncated, "no zip archive")
    _one_line_refusal(text, "no zip archive")
    _one_line_refusal(plain, "plain pickle.*refused unread")
    _one_line_refusal(objects, "Python objects beyond tensors.*refused")
    assert not [w for w in recwarn if "weights_only" in str(w.message) or "pickle" in str(w.message)]


def _unchecked(path, out):
    """The checkpoint at `path` as the first format wrote it: no checksum."""
    checkpoint = torch.load(path, weights_only=True)
    del checkpoint["checksum"]
    checkpoint["format"] = network.FORMAT_UNCHECKED
    torch.save(checkpoint, out)
    return checkpoint


def test_a_checkpoint_without_checksum_is_refused_until_resaved(trained, tmp_path):
    old = _unchecked(trained[0].out, tmp_path / "old.pt")
    _one_line_refusal(tmp_path / "old.pt", "carries no checksum; re-save it once with .*resave_checkpoint")
    raw = bytearray((tmp_path / "old.pt").read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one weight's byte flipped: only the zip record's CRC-32 tells
    (tmp_path / "flipped.pt").write_bytes(raw)
    with pytest.raises(ValueError, match="CRC-32"):
        network.resave_checkpoint(tmp_path / "flipped.pt")
    assert network.resave_checkpoint(tmp_path / "old.pt", tmp_path / "new.pt") == tmp_path / "new.pt"
    new = torch.load(tmp_path / "new.pt", weights_only=True)
    assert new["format"] == network.FORMAT and new["checksum"] == network.checksum(new)
    assert all(torch.equal(old["state_dict"][k], new["state_dict"][k]) for k in old["state_dict"])
    assert all(torch.equal(old["normalisation"][k], new["normalisation"][k]) for k in old["normalisation"])
    assert (old["config"], old["baseline"], old["info"]) == (new["config"], new["baseline"], new["info"])
    load_estimator(tmp_path / "new.pt")


@pytest.mark.parametrize("name", sorted(resources.DEFAULT_MODELS.values()))
def test_shipped_models_carry_their_checksum(name):
    checkpoint = torch.load(resources.asset(name), weights_only=True)
    assert checkpoint["format"] == network.FORMAT and checkpoint["checksum"] == network.checksum(checkpoint)


def test_same_seed_same_model(tmp_path):
    data = write_synthetic(tmp_path / "data", iterations=8)

    def weights(seed: int, name: str) -> dict:
        run_training(data, tmp_path / name, Recipe(epochs=2, seed=seed))
        return torch.load(tmp_path / name, weights_only=True)["state_dict"]

    a, b, c = weights(0, "a.pt"), weights(0, "b.pt"), weights(1, "c.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_interrupted_training_resumes_to_the_same_model(tmp_path, monkeypatch):
    data = write_synthetic(tmp_path / "data", iterations=8)
    run_training(data, tmp_path / "whole.pt", Recipe(epochs=3))
    whole = torch.load(tmp_path / "whole.pt", weights_only=True)
    assert not progress_path(tmp_path / "whole.pt").exists()

    save = fileio.atomic_torch_save
    saved: list[Path] = []

    def save_then_stop(path, obj):
        save(path, obj)
        saved.append(Path(path))
        if Path(path) == progress_path(tmp_path / "resumed.pt") and len(saved) == 2:
            raise KeyboardInterrupt  # killed after its second epoch

    monkeypatch.setattr(fileio, "atomic_torch_save", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        run_training(data, tmp_path / "resumed.pt", Recipe(epochs=3))
    monkeypatch.setattr(fileio, "atomic_torch_save", save)
    assert not (tmp_path / "resumed.pt").exists() and progress_path(tmp_path / "resumed.pt").is_file()
    with pytest.raises(ValueError, match="other data or flags"):
        run_training(data, tmp_path / "resumed.pt", Recipe(epochs=3, seed=1))
    stale = tmp_path / "..resumed.pt.progress.killed00.tmp"  # a run killed while it wrote its state
    stale.write_bytes(b"\0" * 1000)
    report = run_training(data, tmp_path / "resumed.pt", Recipe(epochs=3))
    resumed = torch.load(tmp_path / "resumed.pt", weights_only=True)
    assert report["training"]["resumed_after_epoch"] == 2
    assert all(torch.equal(whole["state_dict"][k], resumed["state_dict"][k]) for k in whole["state_dict"])
    assert not progress_path(tmp_path / "resumed.pt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "data", "resumed.pt", "resumed_loss.png", "resumed_report.json", "resumed_report.md",
        "whole.pt", "whole_loss.png", "whole_report.json", "whole_report.md"]


def test_augmentation_is_seeded_and_off_by_default(tmp_path):
    data = write_synthetic(tmp_path / "data", iterations=8)

    def weights(name: str, **augment) -> dict:
        run_training(data, tmp_path / name, Recipe(epochs=2, **augment))
        return torch.load(tmp_path / name, weights_only=True)["state_dict"]

    plain, a, b = weights("plain.pt"), weights("a.pt", augment_offset=0.5, augment_noise=1.0), \
        weights("b.pt", augment_offset=0.5, augment_noise=1.0)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], plain[k]) for k in a)
    x = torch.zeros((3, 50 * 6))
    assert torch.equal(training.Augmentation(0.0, 0.0, np.ones(6), 50, 0, torch.device("cpu"))(x), x)
    shifted = training.Augmentation(2.0, 0.0, np.full(6, 4.0), 50, 0, torch.device("cpu"))(x).reshape(3, 50, 6)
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
    """The one line on stderr besides the progress bars."""
    lines = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("training:")]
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


def _disk_full_for(monkeypatch, full: Callable[[Path], bool]) -> None:
    """Writes of the files `full` names fail half way with ENOSPC, as on a full disk."""
    staged = fileio._staged

    def write_until_full(path, write):
        if not full(Path(path)):
            return staged(path, write)

        def half_then_full(handle):
            handle.write(b"\0" * 4096)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        return staged(path, half_then_full)

    monkeypatch.setattr(fileio, "_staged", write_until_full)


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_full_disk_at_the_end_writes_nothing_and_keeps_the_state(tmp_path, monkeypatch, capsys):
    data = write_synthetic(tmp_path / "data", iterations=4)
    out = tmp_path / "models" / "m.pt"
    _disk_full_for(monkeypatch, lambda path: path.name == "m_report.md")
    assert main(["--data", str(data), "--out", str(out), "--epochs", "2"]) == 2
    line = one_error_line(capsys)
    assert f"cannot write {out.parent / 'm_report.md'}: No space left on device" in line and "resume" in line
    assert _files(out.parent) == [progress_path(out).name]  # the set is absent, no temporary file is left
    monkeypatch.undo()
    assert main(["--data", str(data), "--out", str(out), "--epochs", "2"]) == 0
    report = json.loads((out.parent / "m_report.json").read_text())
    assert report["training"]["resumed_after_epoch"] == 2
    assert _files(out.parent) == ["m.pt", "m_loss.png", "m_report.json", "m_report.md"]


def test_full_disk_while_saving_the_state_keeps_the_last_one(tmp_path, monkeypatch, capsys):
    data = write_synthetic(tmp_path / "data", iterations=4)
    out = tmp_path / "m.pt"
    states = []

    def second_state(path: Path) -> bool:
        states.extend([path] if path == progress_path(out) else [])
        return len(states) == 2

    _disk_full_for(monkeypatch, second_state)
    assert main(["--data", str(data), "--out", str(out), "--epochs", "3"]) == 2
    assert f"cannot write {progress_path(out)}: No space left on device" in one_error_line(capsys)
    assert _files(tmp_path) == [progress_path(out).name, "data"]
    assert len(torch.load(progress_path(out), weights_only=True)["history"]["train_loss"]) == 1


def test_sigterm_removes_the_temporary_files(tmp_path):
    data = write_synthetic(tmp_path / "data", iterations=4)
    out = tmp_path / "m.pt"
    command = [sys.executable, "-m", "capsim.train", "--data", str(data), "--out", str(out), "--epochs", "100000"]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):
            if progress_path(out).exists():
                break
            time.sleep(0.1)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130
    assert stderr.strip().splitlines()[-1] == "python -m capsim.train: interrupted; run the same command again to resume"
    assert "Traceback" not in stderr
    assert _files(tmp_path) == [progress_path(out).name, "data"]


def test_the_best_validation_epoch_is_kept(tmp_path, monkeypatch):
    """The estimator carries the weights of the epoch with the lowest validation loss, not the last."""
    data = dataset.load(write_synthetic(tmp_path / "data", locations=("wrist",), iterations=8, chunk=4))
    train, val = split_by_trajectory(data.trajectory, 0.25, seed=0)
    losses, weights = iter([0.5, 0.3, 0.4]), []

    def scripted(network, *args):
        weights.append({name: value.detach().clone() for name, value in network.state_dict().items()})
        return next(losses)

    monkeypatch.setattr(training, "_mean_loss", scripted)
    estimator, record = training.fit(data, train, val, Recipe(epochs=3), tmp_path / ".progress")
    assert record["best_epoch"] == estimator.info["best_epoch"] == 2
    assert estimator.info["best_val_loss"] == 0.3 and estimator.info["final_val_loss"] == 0.4
    for name, value in estimator.network.state_dict().items():
        torch.testing.assert_close(value, weights[1][name], rtol=0, atol=0)
    assert any(not torch.equal(value, weights[2][name]) for name, value in estimator.network.state_dict().items())
