"""Training speed of capsim.learning.training beside this machine's dense matmul throughput.

Times one optimisation step at batch 128 (windows gathered from a 100 Hz stream, forward,
backward, Adam) and extrapolates an epoch of 630,000 windows; measures torch's float32 matmul
throughput in the same run, both for a large square product and for the MLP's own layer shapes,
at 1 thread and at all cores. A step costs about 3 x 2 x weights x batch FLOPs (forward, and a
backward pass twice as expensive). Prints a table and writes experiments/results/bench_train.json.

    python experiments/bench_train.py [--device cpu|cuda]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from capsim import fileio
from capsim.learning.network import make_network
from capsim.learning.training import gather, make_optimiser, train_step

WINDOWS = 630_000
BATCH = 128
WINDOW = 50
OUT = Path(__file__).parent / "results" / "bench_train.json"


def seconds_per_call(fn: Callable[[], object], device: torch.device, budget_s: float = 2.0,
                     max_calls: int = 300) -> float:
    """Median wall time of fn after one warm-up call, over as many calls as fit in the budget."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    fn()
    sync()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max_calls and (time.perf_counter() - start < budget_s or len(times) < 3):
        t = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def matmul_gflops(device: torch.device, m: int, k: int, n: int) -> float:
    a, b = torch.randn(m, k, device=device), torch.randn(k, n, device=device)
    return 2 * m * k * n / seconds_per_call(lambda: a @ b, device) / 1e9


def bench(device: torch.device, threads: int) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    stream = torch.randn(WINDOWS + WINDOW - 1, 6, generator=generator).to(device)
    labels = torch.randn(WINDOWS, 4, generator=generator).to(device)
    network = make_network().to(device)
    optimiser = make_optimiser(network, 1e-3)
    weights = sum(m.weight.numel() for m in network if isinstance(m, torch.nn.Linear))
    params = sum(p.numel() for p in network.parameters())
    batches = iter(torch.randint(0, WINDOWS, (5_000, BATCH), generator=generator).to(device))

    def step() -> None:
        idx = next(batches)
        train_step(network, optimiser, gather(stream, idx, WINDOW), labels[idx])

    x, y = gather(stream, next(batches), WINDOW), labels[:BATCH]
    materialised = torch.randn(100_000, WINDOW * 6, generator=generator).to(device)
    step_s = seconds_per_call(step, device)
    compute_s = seconds_per_call(lambda: train_step(network, optimiser, x, y), device)
    gather_s = seconds_per_call(lambda: gather(stream, next(batches), WINDOW), device)
    index_s = seconds_per_call(lambda: materialised[next(batches) % len(materialised)], device)
    flops = 6 * weights * BATCH
    peak = matmul_gflops(device, 2048, 2048, 2048)
    layer = matmul_gflops(device, BATCH, 400, 400)
    return {
        "threads": threads,
        "step_ms": step_s * 1e3,
        "step_without_gather_ms": compute_s * 1e3,
        "gather_ms": gather_s * 1e3,
        "index_materialised_ms": index_s * 1e3,
        "epoch_s": step_s * WINDOWS / BATCH,
        "flops_per_step": flops,
        "parameters": params,
        "step_gflops": flops / step_s / 1e9,
        "matmul_2048_gflops": peak,
        "matmul_128x400x400_gflops": layer,
        "fraction_of_matmul_2048": flops / step_s / 1e9 / peak,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    device = torch.device(parser.parse_args().device)
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device is available")
    cores = os.cpu_count() or 1
    load = os.getloadavg()[0]
    rows = [bench(device, n) for n in sorted({1, cores})] if device.type == "cpu" else [bench(device, 1)]
    result = {
        "device": device.type if device.type == "cpu" else torch.cuda.get_device_name(),
        "torch": torch.__version__,
        "cpu_count": cores,
        "load_average_1min_at_start": load,
        "batch": BATCH,
        "epoch_windows": WINDOWS,
        "runs": rows,
    }
    fileio.atomic_write_json(OUT, result)
    print(f"{result['device']}, torch {torch.__version__}, {cores} cores, 1-min load average {load:.1f} at start")
    print("| threads | step ms | no-gather ms | gather ms | epoch s (630k) | step GFLOP/s | matmul 2048 GFLOP/s "
          "| matmul 128x400x400 GFLOP/s | step / matmul 2048 |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['threads']} | {r['step_ms']:.2f} | {r['step_without_gather_ms']:.2f} | {r['gather_ms']:.3f} | "
              f"{r['epoch_s']:.0f} | {r['step_gflops']:.1f} | {r['matmul_2048_gflops']:.1f} | "
              f"{r['matmul_128x400x400_gflops']:.1f} | {r['fraction_of_matmul_2048']:.0%} |")
    print("wrote experiments/results/bench_train.json")


if __name__ == "__main__":
    main()
