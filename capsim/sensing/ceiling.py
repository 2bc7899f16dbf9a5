"""The information ceiling: a Cramér-Rao bound on the label y from one window of readings.

For a static pose over one window of h samples, the sufficient statistic of the readout model
(`capsim.sensing.readout`) is the window mean of the six counts. Its mean is m(y) = g C(y) (g =
`counts_per_farad`, C the floating capacitances, pin strays included) and its covariance

    Sigma = diag(noise^2 + 1/12) / h + drift_pin^2 I + gain^2 m m^T

(white noise and rounding average down over the window; both Ornstein-Uhlenbeck drifts, with a
time constant of minutes, are constant over it). With J = dm/dy (6 x 4) the Fisher information
is F = J^T Sigma^-1 J and no unbiased estimator of y from the window has a standard deviation
below sqrt(diag(F^-1)) per output. Units: y = (p_y, p_z, theta_y, theta_z) in (m, m, rad, rad),
counts in touchRead units.

Treating the drifts as Gaussian noise of their stationary spread is the bound of an estimator
that sees one window and knows the drifts only by their distribution, as the paper's does.
The rounding term is the uniform-quantisation variance, exact only when the white noise
dithers the rounding (noise above ~0.3 count); for quieter pins it is an approximation.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import solve_triangular

from capsim import geometry
from capsim.sensing.layout import plate_clearance
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor

__all__ = [
    "DEFAULT_READOUT",
    "DEFAULT_STEPS",
    "OUTPUTS",
    "crb",
    "fisher_information",
    "jacobian",
    "limb_clearance",
    "limb_frame_capsule",
    "limb_readings",
    "mean_counts",
    "straight_limb",
    "window_covariance",
]

OUTPUTS = ("p_y", "p_z", "theta_y", "theta_z")
DEFAULT_READOUT = ReadoutConfig()
DEFAULT_STEPS = np.array([2.5e-4, 2.5e-4, 2.5e-3, 2.5e-3])
"""Central-difference half-steps (m, m, rad, rad). The fast path's readings are smooth to ~1e-5
count, under 1e-3 of what these steps move them by; halving the steps changes the bounds by a
median 0.3 % (99th percentile ~5 %, experiments/information_ceiling.py records the check). Where
the wet cloth touches the skin (plate clearance under ~1 cm) its panels switch contact on and off,
the readings jump, and no step gives a Jacobian."""


def limb_frame_capsule(radius: float, half_length: float = 0.5) -> np.ndarray:
    """The straight limb (1, 7) in its own frame: axis along x, one `radius` [m] below the
    origin (so the surface line facing the sensor runs through it), 2 `half_length` long."""
    return np.array([[-half_length, 0.0, -radius, half_length, 0.0, -radius, radius]])


def straight_limb(y: np.ndarray, radius: float, half_length: float = 0.5) -> np.ndarray:
    """Capsules (..., 1, 7) in the sensor frame of the straight limb `limb_frame_capsule` with the
    sensor at label y (..., 4), i.e. at `geometry.label_pose(y)` in the limb's frame
    (`human.sensor_label` of that pose against the limb returns y)."""
    y = np.asarray(y, dtype=float)
    limb = limb_frame_capsule(radius, half_length)
    pose = geometry.label_pose(y)
    rotation, origin = pose[..., :3, :3], pose[..., :3, 3]
    out = np.broadcast_to(limb, (*y.shape[:-1], 1, 7)).copy()
    for s in (slice(0, 3), slice(3, 6)):
        out[..., s] = np.einsum("...mi,...ij->...mj", limb[:, s] - origin[..., None, :], rotation)
    return out


def limb_clearance(y: np.ndarray, radius: float) -> np.ndarray:
    """Plate-to-limb clearance (...) [m] of the straight limb at labels y (..., 4); the fast path
    was fitted down to 4 mm."""
    return plate_clearance(straight_limb(y, radius)).min(axis=-1)


def mean_counts(sensor: Sensor, capsules: np.ndarray, readout: ReadoutConfig = DEFAULT_READOUT) -> np.ndarray:
    """Mean touchRead counts (..., 6) (no noise, no rounding) of the fast path's floating readings."""
    return readout.counts_per_farad * sensor.capacitance(capsules, method="fast", mode="floating")


def limb_readings(sensor: Sensor, radius: float, readout: ReadoutConfig = DEFAULT_READOUT
                  ) -> Callable[[np.ndarray], np.ndarray]:
    """m(y): labels (N, 4) -> mean counts (N, 6) of a straight limb of `radius` under `sensor`."""
    return lambda y: mean_counts(sensor, straight_limb(y, radius), readout)


def jacobian(f: Callable[[np.ndarray], np.ndarray], y: np.ndarray, steps: np.ndarray = DEFAULT_STEPS
             ) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobians (N, K, 4) and values (N, K) of a batched f: (N, 4) -> (N, K)
    at points y (N, 4) (or (4,), giving (K, 4) and (K,)), half-steps `steps` (4,)."""
    y = np.asarray(y, dtype=float)
    single = y.ndim == 1
    y = np.atleast_2d(y)
    steps = np.broadcast_to(np.asarray(steps, dtype=float), (4,))
    n, d = y.shape
    shifts = np.concatenate([np.zeros((1, d)), np.diag(steps), -np.diag(steps)])  # (1 + 2d, d)
    values = np.asarray(f((y[:, None, :] + shifts[None]).reshape(-1, d)), dtype=float).reshape(n, 1 + 2 * d, -1)
    jac = ((values[:, 1:1 + d] - values[:, 1 + d:]) / (2 * steps[None, :, None])).transpose(0, 2, 1)
    return (jac[0], values[0, 0]) if single else (jac, values[:, 0])


def window_covariance(m: np.ndarray, readout: ReadoutConfig = DEFAULT_READOUT, window: int = 50, *,
                      white: bool = True, pin_drift: bool = True, gain_drift: bool = True,
                      rounding: bool = True) -> np.ndarray:
    """Covariance (..., 6, 6) [counts^2] of the window mean of `window` samples at mean counts
    m (..., 6); the flags switch each part (white noise, per-pin drift, common gain drift,
    rounding's 1/12 count^2 per sample) on or off."""
    m = np.asarray(m, dtype=float)
    per_sample = np.zeros(6)
    if white:
        per_sample = per_sample + np.square(readout.noise_std_counts)
    if rounding:
        per_sample = per_sample + 1.0 / 12.0
    cov = np.broadcast_to(np.diag(per_sample / window), (*m.shape[:-1], 6, 6)).copy()
    if pin_drift:
        cov += readout.drift_std_counts**2 * np.eye(6)
    if gain_drift:
        cov += readout.gain_drift_std**2 * m[..., :, None] * m[..., None, :]
    return cov


def fisher_information(jac: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """F = J^T Sigma^-1 J (..., P, P) for Jacobians (..., K, P) and covariances (..., K, K)."""
    return np.swapaxes(jac, -1, -2) @ np.linalg.solve(cov, jac)


def crb(jac: np.ndarray, cov: np.ndarray, prior_std: np.ndarray | None = None) -> np.ndarray:
    """Bound sqrt(diag(F^-1)) (..., P) on each output's standard deviation, in the units of y
    (inf where F is singular). With `prior_std` (P,), F + diag(prior_std^-2) instead: the bound
    of an estimator that also knows y's spread (a Gaussian prior), which beats the unbiased bound
    where the window alone says little. Computed from a QR of the whitened, column-scaled Jacobian, which
    is stable when the outputs' units differ by orders of magnitude."""
    jac, cov = np.asarray(jac, dtype=float), np.asarray(cov, dtype=float)
    if prior_std is not None:  # the prior as P extra, independent unit-variance "readings"
        prior = np.diag(1.0 / np.broadcast_to(np.asarray(prior_std, dtype=float), jac.shape[-1:]))
        jac = np.concatenate([jac, np.broadcast_to(prior, (*jac.shape[:-2], *prior.shape))], axis=-2)
        k = cov.shape[-1]
        big = np.zeros((*cov.shape[:-2], k + len(prior), k + len(prior)))
        big[..., :k, :k] = cov
        big[..., k:, k:] = np.eye(len(prior))
        cov = big
    shape = np.broadcast_shapes(jac.shape[:-2], cov.shape[:-2])
    jac = np.broadcast_to(jac, (*shape, *jac.shape[-2:])).reshape(-1, *jac.shape[-2:])
    cov = np.broadcast_to(cov, (*shape, *cov.shape[-2:])).reshape(-1, *cov.shape[-2:])
    out = np.full((len(jac), jac.shape[-1]), np.inf)
    for i, (j, c) in enumerate(zip(jac, cov)):
        whitened = solve_triangular(np.linalg.cholesky(c), j, lower=True)  # L^-1 J, so F = W^T W
        scale = np.linalg.norm(whitened, axis=0)
        seen = scale > 0  # an output that moves no reading has no information (bound inf)
        if not seen.any():
            continue
        r = np.linalg.qr(whitened[:, seen] / scale[seen], mode="r")
        diag = np.abs(np.diag(r))
        if diag.min() < 1e-12 * diag.max():
            continue  # some combination of the outputs moves no reading: all bounds inf
        out[i, seen] = np.linalg.norm(solve_triangular(r, np.eye(len(r))), axis=1) / scale[seen]
    return out.reshape(*shape, jac.shape[-1])
