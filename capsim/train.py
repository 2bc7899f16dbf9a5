"""Train the paper's estimator on an Algorithm 1 dataset: `python -m capsim.train --data DIR --out FILE`.

Adam (lr 0.001, betas 0.9 and 0.999), batch 128, 100 epochs, MSE on standardised labels
(`capsim.learning.network`). The validation split holds out whole trajectories (a location's iteration),
not windows. Windows are gathered per batch from the standardised 100 Hz streams, never
materialised all at once. The height baseline is fitted on the same training windows. The state
is saved after every epoch; the same command resumes an interrupted run. --augment-offset and
--augment-noise (off by default, beyond the paper) add drift-like offsets and noise to the
training windows.

Writes the checkpoint and, beside it (or into --report DIR), `<stem>_report.json`,
`<stem>_report.md` and `<stem>_loss.png`: MAE and RMSE per output (cm, degrees) of the estimator,
the baseline (p_z only) and the training mean, on the validation split and on every --eval-data
set (collected the same way from other people). Bad input: one line on stderr, exit status 2.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from capsim import __version__, fileio
from capsim.cli import run_command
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

__all__ = ["Augmentation", "TrainArgs", "errors", "evaluate", "fit", "gather", "main", "make_optimiser",
           "progress_path", "run", "split_by_trajectory", "train_step"]

VALIDATION = "validation"


@dataclass
class TrainArgs:
    """Arguments of `python -m capsim.train`."""

    data: Path
    """Dataset folder written by `python -m capsim.collect`."""
    out: Path
    """Checkpoint file to write (weights, configuration, normalisation, baseline)."""
    epochs: int = 100
    """Passes over the training split."""
    seed: int = 0
    """Seed of the validation split, the initial weights and the batch order."""
    batch_size: int = 128
    """Windows per optimisation step."""
    lr: float = 1e-3
    """Adam learning rate (betas 0.9, 0.999)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """cpu, or cuda (used only when asked for; an error where there is none)."""
    threads: int = 1
    """CPU threads of torch. At batch 128 the layers are too small to gain much from more, and on a
    machine shared with other jobs more threads are far slower (experiments/bench_train.py)."""
    val_fraction: float = 0.1
    """Fraction of the trajectories held out for validation."""
    augment_offset: float = 0.0
    """Beyond the paper (0 = off): standard deviation (counts) of a random constant added to each
    electrode over each training window, drawn afresh every batch, as a baseline drift would."""
    augment_noise: float = 0.0
    """Beyond the paper (0 = off): standard deviation (counts) of fresh white noise added to each
    training reading every batch."""
    eval_data: tuple[Path, ...] = ()
    """More dataset folders to report errors on (other people, same procedure and sensor)."""
    report: Path | None = None
    """Folder for the report files (default: the checkpoint's folder)."""

    def __post_init__(self) -> None:
        self.eval_data = tuple(Path(p) for p in self.eval_data)
        for name in ("epochs", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise ValueError(f"--seed must be non-negative, got {self.seed}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"--lr must be positive, got {self.lr}")
        for name in ("augment_offset", "augment_noise"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"--{name.replace('_', '-')} must be a non-negative number, got {getattr(self, name)}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"--val-fraction must lie in (0, 1), got {self.val_fraction}")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"--device must be cpu or cuda, got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("--device cuda was asked for, but no CUDA device is available")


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


_RECIPE = ("epochs", "seed", "batch_size", "lr", "val_fraction", "augment_offset", "augment_noise")
"""The flags that decide the trained weights (with the data)."""


def _recipe(args: TrainArgs) -> dict:
    return {name: getattr(args, name) for name in _RECIPE}


def _progress_key(data: Dataset, args: TrainArgs) -> dict:
    """What a saved training state must match to be resumed."""
    return {"data": str(Path(data.path).resolve()), "data_seed": data.meta["seed"], "windows": len(data.windows),
            **_recipe(args)}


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
    return state


def fit(data: Dataset, train: np.ndarray, val: np.ndarray, args: TrainArgs) -> tuple[Estimator, dict]:
    """Train the estimator on the windows `train` (validation loss on `val` after every epoch) and
    fit the baseline on them; returns both with the training record (losses per epoch, wall time).

    After every epoch the state (weights, optimiser, batch-order generator, losses) is saved
    atomically to `progress_path(args.out)`; a run started again with the same data and flags
    resumes after the last saved epoch and ends with the same weights as an uninterrupted one."""
    started = time.perf_counter()
    h, device = data.meta["window"], torch.device(args.device)
    readings = data.windows.readings
    last = data.windows.starts + h - 1  # row of each window's last sample
    norm = Normalisation.fit(readings[last[train]], data.labels[train])
    stream = torch.from_numpy(((readings - norm.input_mean) / norm.input_std).astype(np.float32)).to(device)
    starts = torch.from_numpy(data.windows.starts).to(device)
    labels = torch.from_numpy(((data.labels - norm.label_mean) / norm.label_std).astype(np.float32)).to(device)
    train_t, val_t = torch.from_numpy(train).to(device), torch.from_numpy(val).to(device)

    torch.manual_seed(args.seed)
    network = make_network(h, readings.shape[1]).to(device)
    optimiser = make_optimiser(network, args.lr)
    generator = torch.Generator().manual_seed(args.seed)
    augment = Augmentation(args.augment_offset, args.augment_noise, norm.input_std, h, args.seed, device)
    steps = math.ceil(len(train) / args.batch_size)
    history: dict[str, list[float]] = {"train_loss": [], "val_loss": []}
    key, progress = _progress_key(data, args), progress_path(args.out)
    earlier_wall_time = 0.0
    state = _load_progress(progress, key)
    if state is not None:
        network.load_state_dict(state["network"])
        optimiser.load_state_dict(state["optimiser"])
        generator.set_state(state["generator"])
        augment.generator.set_state(state["augment_generator"])
        history = {name: list(values) for name, values in state["history"].items()}
        earlier_wall_time = state["wall_time_s"]
    done = len(history["train_loss"])
    with tqdm(total=args.epochs * steps, initial=done * steps, desc="training", unit="step",
              dynamic_ncols=True) as bar:
        for epoch in range(done + 1, args.epochs + 1):
            network.train()
            order = train_t[torch.randperm(len(train), generator=generator).to(device)]
            total = torch.zeros((), device=device)
            for i in range(0, len(order), args.batch_size):
                idx = order[i:i + args.batch_size]
                loss = train_step(network, optimiser, augment(gather(stream, starts[idx], h)), labels[idx])
                total += loss * len(idx)
                bar.update()
                if bar.n % 100 == 0:
                    bar.set_postfix(epoch=epoch, loss=f"{loss.item():.4f}")
            network.eval()
            history["train_loss"].append(total.item() / len(train))
            history["val_loss"].append(_mean_loss(network, stream, starts[val_t], labels[val_t], h))
            bar.set_postfix(epoch=epoch, loss=f"{history['train_loss'][-1]:.4f}", val=f"{history['val_loss'][-1]:.4f}")
            state = {"key": key, "network": network.state_dict(), "optimiser": optimiser.state_dict(),
                     "generator": generator.get_state(), "augment_generator": augment.generator.get_state(),
                     "history": history,
                     "wall_time_s": earlier_wall_time + time.perf_counter() - started}
            fileio.atomic_write_with(progress, lambda handle: torch.save(state, handle))

    free = float(np.mean([data.meta["free_space_counts"][e] for e in CENTRE_ELECTRODES]))
    windows = data.windows.subset(train)
    increase = _chunked(windows, lambda w: HeightBaseline.increase(w, free), "baseline features")
    baseline = HeightBaseline.fit(increase, data.labels[train, 1], free)
    record = {
        "train_windows": len(train), "val_windows": len(val),
        "train_trajectories": len(np.unique(data.trajectory[train])),
        "val_trajectories": len(np.unique(data.trajectory[val])),
        "steps": args.epochs * steps, "loss_curve": history,
        "wall_time_s": earlier_wall_time + time.perf_counter() - started,
        "resumed_after_epoch": done,
    }
    info = {**_recipe(args), "data_seed": data.meta["seed"], "capsim_version": __version__,
            "train_windows": len(train), "final_val_loss": history["val_loss"][-1]}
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
        f"{t['loss_curve']['train_loss'][-1]:.4f}, validation {t['loss_curve']['val_loss'][-1]:.4f}.",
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


def _plot(history: dict, path: Path) -> None:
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
    fileio.atomic_write_with(path, lambda handle: fig.savefig(handle, format="png", dpi=120))
    plt.close(fig)


def run(args: TrainArgs) -> dict:
    """Load the data, train, save the checkpoint and write the report; returns the report. Uses
    `args.threads` CPU threads and restores torch's setting afterwards."""
    previous = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        return _run(args)
    finally:
        torch.set_num_threads(previous)


def _run(args: TrainArgs) -> dict:
    data = datasets.load(args.data)
    extra = {}
    for eval_dir in args.eval_data:
        other = datasets.load(eval_dir)
        _check_compatible(other, data)
        name = Path(eval_dir).name
        if name in extra or name == VALIDATION:
            raise ValueError(f"--eval-data folders need distinct names, none called {VALIDATION!r}; {name!r} is taken")
        extra[name] = other
    folder = Path(args.report) if args.report is not None else Path(args.out).parent
    if Path(args.out).is_dir():
        raise ValueError(f"--out {args.out} is a folder; give a checkpoint file name")
    for path in (Path(args.out).parent, folder):
        path.mkdir(parents=True, exist_ok=True)
    train, val = split_by_trajectory(data.trajectory, args.val_fraction, args.seed)
    estimator, record = fit(data, train, val, args)
    estimator.save(args.out)
    progress_path(args.out).unlink(missing_ok=True)
    evaluations = {VALIDATION: evaluate(estimator, data, val)}
    evaluations.update({name: evaluate(estimator, other) for name, other in extra.items()})
    report = {
        "checkpoint": Path(args.out).name,
        "capsim_version": __version__,
        "data": {"name": Path(args.data).name, "seed": data.meta["seed"], "sensor": data.meta["sensor"],
                 **data.summary()},
        "training": {**record, **_recipe(args), "device": args.device, "threads": args.threads},
        "baseline": asdict(estimator.baseline),
        "evaluations": evaluations,
    }
    stem = Path(args.out).stem
    fileio.atomic_write_json(folder / f"{stem}_report.json", report)
    fileio.atomic_write_text(folder / f"{stem}_report.md", _markdown(report))
    _plot(record["loss_curve"], folder / f"{stem}_loss.png")
    return report


def _report(args: TrainArgs) -> int:
    report = run(args)
    result = report["evaluations"][VALIDATION]["estimator"]["mae"]
    print(f"wrote {args.out}; validation MAE " + ", ".join(f"{k} {v:.2f}" for k, v in result.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m capsim.train`: flags from `TrainArgs` (exit status 2 and one error line on bad input)."""
    return run_command(TrainArgs, _report, argv, prog="python -m capsim.train", description=__doc__.splitlines()[0],
                       errors=(ValueError, OSError))


if __name__ == "__main__":
    sys.exit(main())
