"""The fit of the fast path's surrogate to reference solves (`python -m capsim.fastpath_fit` runs it).

An ensemble of MLPs (torch) learns the changes of the network seen from the electrodes and the
limb (the Maxwell matrix for bare electrodes, which the gown uses too; the wet cloth's complex
admittance with the cloth nodes eliminated) from solved poses (`capsim.sensing.fastpath.solves`),
with the layout's two mirror symmetries as augmentation and a second loss term on the readings
themselves (`ReadingsLoss`). The members are fitted side by side on worker processes, with the
same result for any number of them.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from capsim.constants import N_ELECTRODES
from capsim.sensing.circuit import measure
from capsim.sensing.fastpath import features
from capsim.sensing.fastpath import surrogate as fastpath
from capsim.sensing.fastpath.solves import PF, PoseSet, geometry_sensor, tolerance
from capsim.sensing.sensor import Sensor

__all__ = ["INPUT_STD_FLOOR", "READINGS_WEIGHT", "WEIGHT_DECAY", "ReadingsLoss", "circuit_readings", "decode_torch",
           "fit", "fit_member", "mirror", "output_weights", "training_arrays"]

WEIGHT_DECAY = 1e-3
READINGS_WEIGHT = 0.3
"""Weight of the `ReadingsLoss` term against the network's (0: the network alone)."""
INPUT_STD_FLOOR = 0.1
"""Inputs that barely vary over the training poses (a cloth quad rarely touched) are scaled by
at least this, so that a pose outside them does not take the networks far out of range."""


def mirror(capsules: np.ndarray, maxwell: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Reflect a pose through the plane x = 0 (axis 0) or y = 0 (axis 1) of the sensor."""
    flipped = capsules.copy()
    flipped[..., [axis, axis + 3]] *= -1
    index = np.arange(N_ELECTRODES).reshape(2, 3)
    index = index[:, ::-1] if axis == 0 else index[::-1, :]
    perm = np.concatenate([index.ravel(), np.arange(N_ELECTRODES, maxwell.shape[-1])])
    return flipped, maxwell[..., perm, :][..., :, perm]


def training_arrays(poses: PoseSet) -> tuple[np.ndarray, np.ndarray]:
    """Features and encoded targets of a pose set, augmented by both mirror symmetries of the layout."""
    x, y = [], []
    k = poses.maxwell.shape[-1]
    cloth = fastpath.fit_parameters(geometry_sensor("cloth")) if np.iscomplexobj(poses.maxwell) else None
    for capsules, maxwell in zip(poses.capsules, poses.maxwell):
        change = maxwell.copy()
        change[: k - 1, : k - 1] -= poses.free_space
        variants = [(capsules, change)]
        variants.append(mirror(capsules, change, 0))
        variants += [mirror(c, m, 1) for c, m in variants]
        for c, m in variants:
            x.append(features.features(c, cloth))
            y.append(fastpath.encode(m))
    return np.array(x), np.array(y)


def output_weights(k: int) -> np.ndarray:
    """Loss weight of each encoded target: the electrodes' own capacitances matter most.

    Readings are dominated by C_ii (and, with the cloth, by the coupling through the cloth);
    the electrode-limb couplings enter through the body's earth coupling and the mutual terms
    between electrodes through the floating neighbours, both as small corrections.
    """
    iu = np.triu_indices(k)
    limb = k - 1
    weights = np.where(iu[0] == iu[1], 1.0, 0.2)
    weights[(iu[1] >= N_ELECTRODES) & (iu[0] != iu[1])] = 0.5
    weights[(iu[0] == limb) & (iu[1] == limb)] = 0.1
    return weights


@dataclass(frozen=True)
class ReadingsLoss:
    """A second loss term: the readings the predicted network gives through the exact circuit.

    A reading is a combination of network entries (through the floating neighbours and, with
    the wet cloth, small differences of large changes near the plate), so errors of the
    network that are small entry by entry can be large in the readings; this term
    weighs each reading's error in units of its target `tolerance` (log1p of the squared
    ratio, so that a few poses the network cannot follow do not dominate), in both modes,
    with the circuit of the sensor fitted to (pin strays, body-to-earth coupling).
    """

    weight: float
    readings: np.ndarray
    """Reference readings (N, 12) of the training variants: grounded, then floating; farads."""
    tolerance: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray
    free_space: np.ndarray
    stray: np.ndarray
    body: float

    @classmethod
    def build(cls, weight: float, sensor: Sensor, y: np.ndarray, free_space: np.ndarray,
              y_mean: np.ndarray, y_std: np.ndarray) -> "ReadingsLoss":
        """The term for encoded targets `y` of networks around `free_space`, measured by `sensor`."""
        if sensor.body_ground_capacitance is None:
            raise ValueError("the readings loss needs a floating limb (body_ground_capacitance)")
        k = len(free_space) + 1
        network = fastpath.decode(y, k)
        network[..., :-1, :-1] += free_space
        readings = np.concatenate([measure(sensor, network, True, m) for m in ("grounded", "floating")], axis=-1)
        free = np.concatenate([measure(sensor, free_space, False, m) for m in ("grounded", "floating")], axis=-1)
        return cls(weight, readings, tolerance(readings - free), y_mean, y_std, free_space,
                   np.array(sensor.stray_capacitance), sensor.body_ground_capacitance)

    def torch_terms(self):
        """Torch tensors, in pF: the references, their tolerances, the decoding's mean and std, and
        the circuit's fixed network and strays (`circuit_readings`)."""
        import torch

        k = len(self.free_space) + 1
        fixed = np.zeros((k, k), dtype=complex)
        fixed[:-1, :-1] = self.free_space
        fixed[-1, -1] = self.body
        stray = np.zeros(k)
        stray[:N_ELECTRODES] = self.stray
        return (torch.tensor(self.readings * PF), torch.tensor(self.tolerance * PF), torch.tensor(self.output_mean),
                torch.tensor(self.output_std), torch.tensor(fixed * PF), torch.tensor(np.diag(stray) * PF))


def circuit_readings(change, fixed, stray):
    """Both modes' readings (B, 12), torch: `capsim.sensing.sensor.measure` of the networks
    change + fixed (B, K, K, the limb floating on its earth coupling in `fixed`), with the pin
    strays `stray` (K, K diagonal) in floating mode. The reading Im(I) / omega of a network
    Y / (j omega) is the real part of the same circuit solved for that network."""
    import torch

    network = change + fixed
    e, free = slice(0, N_ELECTRODES), slice(N_ELECTRODES, None)
    schur = network[:, e, e] - network[:, e, free] @ torch.linalg.solve(network[:, free, free], network[:, free, e])
    grounded = torch.diagonal(schur, dim1=-2, dim2=-1).real
    impedance = torch.linalg.inv(network + stray)
    floating = 1.0 / torch.diagonal(impedance, dim1=-2, dim2=-1)[:, e]
    return torch.cat([grounded, floating.real], dim=-1)


def decode_torch(standardised, mean, std, k: int):
    """`capsim.sensing.fastpath.surrogate.decode` of standardised outputs (B, T), torch, in pF, complex."""
    import torch

    values = torch.sinh(standardised.double() * std + mean) * (fastpath.ASINH_SCALE * PF)
    iu = np.triu_indices(k)
    n = len(iu[0])
    values = torch.complex(values[:, :n], values[:, n:]) if values.shape[-1] == 2 * n else values.to(torch.complex128)
    out = torch.zeros(len(values), k, k, dtype=torch.complex128)
    out[:, iu[0], iu[1]] = values
    out[:, iu[1], iu[0]] = values
    return out


def fit(poses: PoseSet, epochs: int, seed: int, members: int = 2, hidden: int = 256, layers: int = 3,
        workers: int = 1, readings_weight: float = READINGS_WEIGHT) -> fastpath.Surrogate:
    """Fit an ensemble of MLPs, member m from seed 1000 * seed + m (see `fit_member`), the members
    on `workers` processes side by side (the same result for any number). A positive
    `readings_weight` adds the `ReadingsLoss` with the default sensor of the poses' geometry."""
    x, y = training_arrays(poses)
    x_mean, x_std = x.mean(0), np.maximum(x.std(0), INPUT_STD_FLOOR)
    y_mean, y_std = y.mean(0), y.std(0) + 1e-6
    cloth = np.iscomplexobj(poses.maxwell)
    weight = output_weights(poses.maxwell.shape[-1])
    if cloth:
        weight = np.tile(weight, 2)  # the real and the imaginary parts alike
    readings_loss = None
    if readings_weight > 0:
        sensor = geometry_sensor("cloth" if cloth else "bare")
        readings_loss = ReadingsLoss.build(readings_weight, sensor, y, poses.free_space, y_mean, y_std)
    jobs = [((x - x_mean) / x_std, (y - y_mean) / y_std, weight, epochs, 1000 * seed + m, hidden, layers, readings_loss)
            for m in range(members)]
    if workers <= 1 or members == 1:
        fitted = tuple(fit_member(*job) for job in jobs)
    else:
        with ProcessPoolExecutor(min(workers, members)) as pool:
            fitted = tuple(pool.map(fit_member, *zip(*jobs)))
    fitted_with = fastpath.fit_parameters(geometry_sensor("cloth" if cloth else "bare"))
    return fastpath.Surrogate(x_mean, x_std, y_mean, y_std, fitted, poses.free_space, fitted_with)


def fit_member(
    x: np.ndarray, y: np.ndarray, weight: np.ndarray, epochs: int, seed: int, hidden: int, layers: int,
    readings_loss: ReadingsLoss | None = None,
) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """One MLP on standardised data: AdamW, cosine-decayed learning rate, weighted MSE (plus the
    readings loss, if any)."""
    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)  # small matrices: one thread is fastest and deterministic
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    xt, yt = torch.tensor(x, dtype=torch.float32), torch.tensor(y, dtype=torch.float32)
    wt = torch.tensor(weight, dtype=torch.float32)
    if readings_loss is not None:
        readings, tol, mean, std, fixed, stray = readings_loss.torch_terms()
        k = len(fixed)
    sizes = [x.shape[1]] + [hidden] * layers + [y.shape[1]]
    modules = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        modules += [torch.nn.Linear(a, b), torch.nn.ReLU()]
    net = torch.nn.Sequential(*modules[:-1])
    batch = 128
    optimiser = torch.optim.AdamW(net.parameters(), lr=2e-3, weight_decay=WEIGHT_DECAY)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, epochs * int(np.ceil(len(xt) / batch)))
    with tqdm(range(epochs), desc=f"fitting fast path (seed {seed})", unit="epoch") as bar:
        for _ in bar:
            order = torch.randperm(len(xt), generator=generator)
            for start in range(0, len(xt), batch):
                idx = order[start:start + batch]
                out = net(xt[idx])
                loss = torch.mean(wt * (out - yt[idx]) ** 2)
                if readings_loss is not None:
                    got = circuit_readings(decode_torch(out, mean, std, k), fixed, stray)
                    ratio = (got - readings[idx]) / tol[idx]
                    loss = loss + readings_loss.weight * torch.mean(torch.log1p(ratio**2))
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                schedule.step()
            bar.set_postfix(loss=f"{loss.item():.2e}")
    return tuple(
        (m.weight.detach().double().numpy().T.copy(), m.bias.detach().double().numpy().copy())
        for m in net if isinstance(m, torch.nn.Linear)
    )
