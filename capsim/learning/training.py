"""Training of the paper's estimator on an Algorithm 1 dataset (`python -m capsim.train` is its command).

Adam (lr 0.001, betas 0.9 and 0.999), batch 128, 100 epochs, MSE on standardised labels
(`capsim.learning.network`). The validation split holds out whole trajectories (a location's
iteration), not windows. Windows are gathered per batch from the standardised 100 Hz streams,
never materialised all at once. The height baseline is fitted on the same training windows. The
state is saved after every epoch (`progress_path`); the same run started again resumes. Optional
drift-like offsets and noise (`Augmentation`, off by default, beyond the paper) are added to the
training windows.

`run_training` writes the checkpoint with `<stem>_report.json`, `<stem>_report.md` and
`<stem>_loss.png` as one set (`capsim.fileio.atomic_write_set`): MAE and RMSE per output (cm,
degrees) of the estimator, the baseline (p_z only) and the training mean, on the validation split
and on every further dataset (collected the same way from other people). Until the set is
written the training state stays, so a run that fails there (a full disk) resumes after its last
epoch; temporary files of an earlier run killed mid-write are removed when it starts.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from capsim import __version__, fileio
from capsim.constants import LABEL_NAMES
from capsim.learning import dataset as datasets
from capsim.learning.dataset import Dataset, Windows, same_free_space
from capsim.learning.network import (
    CENTRE_ELECTRODES,
    Estimator,
    HeightBaseline,
    Normalisation,
    make_network,
)

__all__ = ["VALIDATION", "Augmentation", "Recipe", "errors", "evaluate", "fit", "gather", "make_optimiser",
           "output_files", "progress_path", "run_training", "split_by_trajectory", "train_step"]

VALIDATION = "validation"
"""The report's name of the held-out split."""


@dataclass(frozen=True)
class Recipe:
    """What decides the trained weights besides the data (the flags of `python -m capsim.train`)."""

    epochs: int = 100
    seed: int = 0
    """Seeds the validation split, the initial weights, the batch order and the augmentation."""
    batch_size: int = 128
    lr: float = 1e-3
    val_fraction: float = 0.1
    augment_offset: float = 0.0
    """Standard deviation of a per-window constant offset of each electrode [counts]; 0 = off."""
    augment_noise: float = 0.0
    """Standard deviation of white noise on each training reading [counts]; 0 = off."""


def split_by_trajectory(trajectory: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Window indices (train, validation): a seeded `val_fraction` of the trajectories (at least one,
    never all) goes to validation, with every window of each. A trajectory is assigned the windows
    whose label lies in it; the first h - 1 of them begin in the trajectory before."""
    ids = np.unique(trajectory)
    if len(ids) < 2:
        raise ValueError(f"a split by trajectory needs at least 2 trajectories, the dataset has {len(ids)}")
    n_val = min(max(1, round(val_fraction * len(ids))), len(ids) - 1)
    held_out = np.random.default_rng(seed).permutation(ids)[:n_val]
    is_val = np.isin(trajectory, held_out)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def gather(stream: torch.Tensor, starts: torch.Tensor, window: int) -> torch.Tensor:
    """(B, window * C) flattened windows stream[s : s + window] (time-major) for each start s."""
    rows = starts[:, None] + torch.arange(window, device=stream.device)
    return stream[rows].reshape(len(starts), -1)


class Augmentation:
    """Random drift-like offsets and white noise (counts) added to standardised training windows
    (B, window * channels, time-major); the identity when both are 0. Seeded by its own generator."""

    def __init__(self, offset: float, noise: float, input_std: np.ndarray, window: int, seed: int,
                 device: torch.device):
        scale = torch.from_numpy(1.0 / np.asarray(input_std, dtype=np.float32)).to(device)
        self.offset, self.noise = offset * scale, noise * scale
        self.active = offset > 0 or noise > 0
        self.window = window
        self.generator = torch.Generator().manual_seed(seed + 1)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if not self.active:
            return x
        b, c = len(x), len(self.offset)
        offset = torch.randn((b, 1, c), generator=self.generator).to(x.device) * self.offset
        noise = torch.randn((b, self.window, c), generator=self.generator).to(x.device) * self.noise
        return x + (offset + noise).reshape(b, -1)


def make_optimiser(network: torch.nn.Module, lr: float) -> torch.optim.Adam:
    """The paper's Adam (betas 0.9, 0.999); the fused kernel, a fifth faster per step on CPU."""
    return torch.optim.Adam(network.parameters(), lr=lr, betas=(0.9, 0.999), fused=True)


def train_step(network: torch.nn.Module, optimiser: torch.optim.Optimizer, x: torch.Tensor,
               y: torch.Tensor) -> torch.Tensor:
    """One Adam step on the MSE of a batch; returns the loss (before the step)."""
    loss = torch.nn.functional.mse_loss(network(x), y)
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
    return loss.detach()


def _mean_loss(network: torch.nn.Module, stream: torch.Tensor, starts: torch.Tensor, labels: torch.Tensor,
               window: int, chunk: int = 8192) -> float:
    total = torch.zeros((), device=stream.device)
    with torch.no_grad():
        for i in range(0, len(starts), chunk):
            y = labels[i:i + chunk]
            total += torch.nn.functional.mse_loss(network(gather(stream, starts[i:i + chunk], window)), y,
                                                  reduction="sum") / y.shape[1]
    return total.item() / len(starts)


def _chunked(windows: Windows, fn: Callable[[np.ndarray], np.ndarray], desc: str, chunk: int = 8192) -> np.ndarray:
    """fn over the windows, a chunk at a time."""
    parts = [fn(windows[i:i + chunk]) for i in tqdm(range(0, len(windows), chunk), desc=desc, unit="chunk",
                                                    leave=False, disable=len(windows) <= 4 * chunk)]
    return np.concatenate(parts)


def progress_path(out: str | Path) -> Path:
    """Where training keeps its state after every epoch (beside the checkpoint); removed once the
    checkpoint is written."""
    out = Path(out)
    return out.with_name(f".{out.name}.progress")


def _progress_key(data: Dataset, recipe: Recipe) -> dict:
    """What a saved training state must match to be resumed."""
    return {"data": str(Path(data.path).resolve()), "data_seed": data.meta["seed"], "windows": len(data.windows),
            **asdict(recipe)}


def _load_progress(path: Path, key: dict) -> dict | None:
    """The saved state at `path` (None if there is none); an error if it belongs to another run."""
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - any unreadable file gets the same message
        raise ValueError(f"{path} holds no readable training state ({str(error).splitlines()[0]}); "
                         "delete it to start over") from None
    if not isinstance(state, dict) or state.get("key") != key:
        raise ValueError(f"{path} holds the state of a training run with other data or flags; "
                         "delete it or repeat that run's flags")
    if "best" not in state:
        raise ValueError(f"{path} holds the state of an older training run without its best epoch; "
                         "delete it to start over")
    return state


def fit(data: Dataset, train: np.ndarray, val: np.ndarray, recipe: Recipe, progress: Path,
        device: str = "cpu") -> tuple[Estimator, dict]:
    """Train the estimator on the windows `train` (validation loss on `val` after every epoch) and
    fit the baseline on them; returns both with the training record (losses per epoch, wall time).
    The estimator carries the weights of the epoch with the lowest validation loss (its number in
    `info["best_epoch"]`), not necessarily the last epoch's.

    After every epoch the state (weights, optimiser, batch-order generator, losses) is saved
    atomically to `progress` (`progress_path`); a run started again with the same data and recipe
    resumes after the last saved epoch and ends with the same weights as an uninterrupted one."""
    started = time.perf_counter()
    h, device = data.meta["window"], torch.device(device)
    readings = data.windows.readings
    last = data.windows.starts + h - 1  # row of each window's last sample
    norm = Normalisation.fit(readings[last[train]], data.labels[train])
    stream = torch.from_numpy(((readings - norm.input_mean) / norm.input_std).astype(np.float32)).to(device)
    starts = torch.from_numpy(data.windows.starts).to(device)
    labels = torch.from_numpy(((data.labels - norm.label_mean) / norm.label_std).astype(np.float32)).to(device)
    train_t, val_t = torch.from_numpy(train).to(device), torch.from_numpy(val).to(device)

    torch.manual_seed(recipe.seed)
    network = make_network(h, readings.shape[1]).to(device)
    optimiser = make_optimiser(network, recipe.lr)
    generator = torch.Generator().manual_seed(recipe.seed)
    augment = Augmentation(recipe.augment_offset, recipe.augment_noise, norm.input_std, h, recipe.seed,
                           device)
    steps = math.ceil(len(train) / recipe.batch_size)
    history: dict[str, list[float]] = {"train_loss": [], "val_loss": []}
    key = _progress_key(data, recipe)
    earlier_wall_time = 0.0
    best: dict = {"epoch": 0, "val_loss": math.inf, "network": None}
    state = _load_progress(progress, key)
    if state is not None:
        network.load_state_dict(state["network"])
        optimiser.load_state_dict(state["optimiser"])
        generator.set_state(state["generator"])
        augment.generator.set_state(state["augment_generator"])
        history = {name: list(values) for name, values in state["history"].items()}
        earlier_wall_time = state["wall_time_s"]
        best = state["best"]
    done = len(history["train_loss"])
    with tqdm(total=recipe.epochs * steps, initial=done * steps, desc="training", unit="step",
              dynamic_ncols=True) as bar:
        for epoch in range(done + 1, recipe.epochs + 1):
            network.train()
            order = train_t[torch.randperm(len(train), generator=generator).to(device)]
            total = torch.zeros((), device=device)
            for i in range(0, len(order), recipe.batch_size):
                idx = order[i:i + recipe.batch_size]
                loss = train_step(network, optimiser, augment(gather(stream, starts[idx], h)), labels[idx])
                total += loss * len(idx)
                bar.update()
                if bar.n % 100 == 0:
                    bar.set_postfix(epoch=epoch, loss=f"{loss.item():.4f}")
            network.eval()
            history["train_loss"].append(total.item() / len(train))
            history["val_loss"].append(_mean_loss(network, stream, starts[val_t], labels[val_t], h))
            if not math.isfinite(best["val_loss"]) or history["val_loss"][-1] < best["val_loss"]:
                best = {"epoch": epoch, "val_loss": history["val_loss"][-1],
                        "network": {name: value.detach().clone() for name, value in network.state_dict().items()}}
            bar.set_postfix(epoch=epoch, loss=f"{history['train_loss'][-1]:.4f}", val=f"{history['val_loss'][-1]:.4f}")
            state = {"key": key, "network": network.state_dict(), "optimiser": optimiser.state_dict(),
                     "generator": generator.get_state(), "augment_generator": augment.generator.get_state(),
                     "history": history, "best": best,
                     "wall_time_s": earlier_wall_time + time.perf_counter() - started}
            fileio.atomic_torch_save(progress, state)

    network.load_state_dict(best["network"])
    free = float(np.mean([data.meta["free_space_counts"][e] for e in CENTRE_ELECTRODES]))
    windows = data.windows.subset(train)
    increase = _chunked(windows, lambda w: HeightBaseline.increase(w, free), "baseline features")
    baseline = HeightBaseline.fit(increase, data.labels[train, 1], free)
    record = {
        "train_windows": len(train), "val_windows": len(val),
        "train_trajectories": len(np.unique(data.trajectory[train])),
        "val_trajectories": len(np.unique(data.trajectory[val])),
        "steps": recipe.epochs * steps, "loss_curve": history,
        "wall_time_s": earlier_wall_time + time.perf_counter() - started,
        "resumed_after_epoch": done, "best_epoch": best["epoch"],
    }
    info = {**asdict(recipe), "data_seed": data.meta["seed"], "capsim_version": __version__,
            "train_windows": len(train), "final_val_loss": history["val_loss"][-1],
            "best_epoch": best["epoch"], "best_val_loss": best["val_loss"]}
    estimator = Estimator(network, norm, data.meta["sensor"], baseline, h, readings.shape[1], info=info)
    return estimator, record


_SCALE = {"p_y": ("cm", 100.0), "p_z": ("cm", 100.0), "theta_y": ("deg", 180 / math.pi),
          "theta_z": ("deg", 180 / math.pi)}
"""Report unit and factor from SI of each output."""


def errors(predicted: np.ndarray, truth: np.ndarray, names: tuple[str, ...] = LABEL_NAMES) -> dict:
    """MAE and RMSE of each output (n, len(names)), in cm and degrees: {"mae": {"p_z_cm": ...}, "rmse": {...}}."""
    diff = np.asarray(predicted, dtype=float) - np.asarray(truth, dtype=float)
    out: dict[str, dict[str, float]] = {"mae": {}, "rmse": {}}
    for j, name in enumerate(names):
        unit, scale = _SCALE[name]
        out["mae"][f"{name}_{unit}"] = float(np.mean(np.abs(diff[:, j])) * scale)
        out["rmse"][f"{name}_{unit}"] = float(np.sqrt(np.mean(diff[:, j] ** 2)) * scale)
    return out


def evaluate(estimator: Estimator, data: Dataset, indices: np.ndarray | None = None) -> dict:
    """Errors of the estimator, the baseline (p_z) and the training mean on the windows `indices`
    (default all) of a dataset."""
    windows = data.windows if indices is None else data.windows.subset(indices)
    labels = data.labels if indices is None else data.labels[indices]
    predicted = _chunked(windows, estimator.predict, "evaluating")
    height = _chunked(windows, estimator.baseline.predict, "baseline")
    mean = np.broadcast_to(estimator.normalisation.label_mean, labels.shape)
    return {
        "windows": len(labels),
        "estimator": errors(predicted, labels),
        "baseline": errors(height[:, None], labels[:, [1]], ("p_z",)),
        "mean": errors(mean, labels),
    }


def _check_compatible(data: Dataset, reference: Dataset) -> None:
    for key in ("window", "sensor", "free_space_counts"):
        same = (same_free_space(data.meta[key], reference.meta[key]) if key == "free_space_counts"
                else data.meta[key] == reference.meta[key])
        if not same:
            raise ValueError(f"dataset {data.path} has another {key} than the training data {reference.path}")


def _markdown(report: dict) -> str:
    t, b = report["training"], report["baseline"]
    lines = [
        f"# Training report: {report['checkpoint']}",
        "",
        f"Trained on `{report['data']['name']}` ({t['train_windows']} windows, {t['train_trajectories']} trajectories; "
        f"validation {t['val_windows']} windows, {t['val_trajectories']} trajectories held out whole) for "
        f"{t['epochs']} epoch{'s' * (t['epochs'] != 1)}, batch {t['batch_size']}, Adam lr {t['lr']}, seed {t['seed']}, "
        f"on {t['device']} ({t['threads']} CPU threads) in {t['wall_time_s']:.0f} s. Final loss (MSE of standardised labels): train "
        f"{t['loss_curve']['train_loss'][-1]:.4f}, validation {t['loss_curve']['val_loss'][-1]:.4f}. The checkpoint "
        f"holds epoch {t['best_epoch']}, the lowest validation loss "
        f"({t['loss_curve']['val_loss'][t['best_epoch'] - 1]:.4f}); the evaluations below are of it.",
        "",
        f"Baseline (height only): p_z = {b['alpha']:.4g} m counts / (x + {b['beta']:.4g} counts), x = mean reading of "
        f"electrodes {b['electrodes']} over the window minus {b['free_space_counts']:.1f} counts (free space).",
        "",
        "| data | windows | predictor | MAE p_y cm | MAE p_z cm | MAE theta_y deg | MAE theta_z deg "
        "| RMSE p_y cm | RMSE p_z cm | RMSE theta_y deg | RMSE theta_z deg |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    keys = [f"{name}_{_SCALE[name][0]}" for name in LABEL_NAMES]
    for name, result in report["evaluations"].items():
        for predictor in ("estimator", "baseline", "mean"):
            cells = [f"{result[predictor][m][k]:.2f}" if k in result[predictor][m] else "-"
                     for m in ("mae", "rmse") for k in keys]
            lines.append(f"| {name} | {result['windows']} | {predictor} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _plot(history: dict) -> bytes:
    """The loss curves as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    epochs = np.arange(1, len(history["train_loss"]) + 1)
    ax.semilogy(epochs, history["train_loss"], label="train")
    ax.semilogy(epochs, history["val_loss"], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (standardised labels)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    return buffer.getvalue()


def output_files(out: str | Path, report: str | Path | None = None) -> tuple[Path, Path, Path, Path]:
    """The set a training run writes: the checkpoint `out`, and in `report` (default its folder)
    `<stem>_report.json`, `<stem>_report.md` and `<stem>_loss.png`."""
    out = Path(out)
    folder = Path(report) if report is not None else out.parent
    return out, folder / f"{out.stem}_report.json", folder / f"{out.stem}_report.md", folder / f"{out.stem}_loss.png"


def run_training(data_path: str | Path, out: str | Path, recipe: Recipe = Recipe(), eval_data: Sequence[str | Path] = (),
                 report: str | Path | None = None, device: str = "cpu", threads: int = 1) -> dict:
    """Load the data, train (resuming a saved state), and write the checkpoint and the report as
    one set (`output_files`); returns the report. Uses `threads` CPU threads and restores torch's
    setting afterwards. Bad data: ValueError or FileNotFoundError; a refused write: OSError naming
    its file, with the training state kept."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _run(Path(data_path), Path(out), recipe, tuple(Path(p) for p in eval_data), report, device, threads)
    finally:
        torch.set_num_threads(previous)


def _run(data_path: Path, out: Path, recipe: Recipe, eval_data: tuple[Path, ...], report: str | Path | None,
         device: str, threads: int) -> dict:
    data = datasets.load(data_path)
    extra = {}
    for eval_dir in eval_data:
        other = datasets.load(eval_dir)
        _check_compatible(other, data)
        if eval_dir.name in extra or eval_dir.name == VALIDATION:
            raise ValueError(f"--eval-data folders need distinct names, none called {VALIDATION!r}; "
                             f"{eval_dir.name!r} is taken")
        extra[eval_dir.name] = other
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; give a checkpoint file name")
    files, progress = output_files(out, report), progress_path(out)
    for path in (*files, progress):
        path.parent.mkdir(parents=True, exist_ok=True)
        fileio.remove_temporaries_of(path)  # left by a run killed mid-write
    train, val = split_by_trajectory(data.trajectory, recipe.val_fraction, recipe.seed)
    estimator, record = fit(data, train, val, recipe, progress, device)
    evaluations = {VALIDATION: evaluate(estimator, data, val)}
    evaluations.update({name: evaluate(estimator, other) for name, other in extra.items()})
    result = {
        "checkpoint": out.name,
        "capsim_version": __version__,
        "data": {"name": data_path.name, "seed": data.meta["seed"], "sensor": data.meta["sensor"],
                 **data.summary()},
        "training": {**record, **asdict(recipe), "device": device, "threads": threads},
        "baseline": asdict(estimator.baseline),
        "evaluations": evaluations,
    }
    contents = (fileio.torch_bytes(estimator.checkpoint()), fileio.json_text(result), _markdown(result),
                _plot(record["loss_curve"]))
    fileio.atomic_write_set(dict(zip(files, contents)))
    progress.unlink(missing_ok=True)
    return result
