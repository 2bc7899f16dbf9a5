"""The likelihood estimator: the maximum a posteriori sensor pose under the sensor's own physics.

`Likelihood` needs no training. Its measurement model is the fast path: the mean counts
m(x) = g C(x) (`capsim.sensing.ceiling.mean_counts`) of the straight limb
`capsim.sensing.ceiling.straight_limb` at the label y = (p_y, p_z, theta_y, theta_z) with radius r,
the state x = (y, r). Its likelihood is the readout's noise model (`capsim.sensing.readout`) for the
window mean z of the 50 samples, the sufficient statistic of a static window:

    z ~ N(m(x), Sigma(m)),   Sigma = diag(noise^2 + 1/12) / 50 + drift_pin^2 I + gain^2 m m^T

(`capsim.sensing.ceiling.window_covariance`). The white noise and the rounding average down over the
window; the two drifts are Ornstein-Uhlenbeck processes with a time constant of minutes, so over
one window they are an additive offset per pin and a common relative gain, both Gaussian.

Nuisance states. The per-pin offsets and the common gain enter linearly and are Gaussian, so they
are marginalised exactly (for the gain, to first order in its 1e-3 spread) by adding their
covariance to Sigma, which costs nothing. Estimating them instead would add seven states that one
window cannot separate from the pose (six readings), and across windows they stay correlated for
minutes, so the prior alone would decide them: marginalising gives the same answer. The limb
radius enters non-linearly and is estimated jointly, with a Gaussian prior over the radii of the
limb segments the cover's task senses, across the project's people (`radius_prior`).

Tracking. The estimator is called at 10 Hz on windows that overlap by 80 % and share their drift,
so consecutive estimates are not independent evidence; the last estimate is kept only as an anchor
with a random-walk spread of `MOTION_STD` per call (a motion prior), not as a propagated posterior.
Each call takes `iterations` Levenberg-Marquardt steps from the last estimate; each step evaluates
the fast path once, on the centre and its forward-difference neighbours in one batch. At a static
pose the fixed point is the window's MAP under the radius prior, with a flat prior on the pose. The
first call after `reset` starts from the best height of a coarse grid (`GRID_P_Z`) and takes
`first_iterations` steps. Budget: under 10 ms a call on one core
(experiments/results/likelihood_bench.md).
"""

from __future__ import annotations

import numpy as np

from capsim import geometry
from capsim.constants import N_CHANNELS, WINDOW
from capsim.sensing import ceiling
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor
from capsim.world import human

__all__ = ["LOWER", "MOTION_STD", "STEPS", "UPPER", "Likelihood", "radius_prior"]

STEPS = np.array([2.5e-4, 2.5e-4, 2.5e-3, 2.5e-3, 2.5e-4])
"""Forward-difference steps of the state (p_y, p_z, theta_y, theta_z, r) (m, m, rad, rad, m)."""
MOTION_STD = np.array([0.005, 0.005, np.radians(3.0), np.radians(3.0), 0.002])
"""Random-walk spread of the state per call (0.1 s): the motion prior."""
LOWER = np.array([-0.15, 0.002, -0.6, -0.6, 0.015])
UPPER = np.array([0.15, 0.25, 0.6, 0.6, 0.12])
"""Bounds of the state (m, m, rad, rad, m): the plate above the limb, the fast path's range."""
DAMPING = 1e-3
"""Smallest Levenberg-Marquardt damping (relative to the normal matrix's diagonal); it grows tenfold
on a rejected step, shrinks tenfold on an accepted one and carries over to the next call."""
MIN_CLEARANCE = 0.004
"""Smallest plate-to-limb clearance (m) of a state: the fast path was fitted down to 4 mm."""
GRID_P_Y = np.array([0.0])
GRID_P_Z = np.geomspace(0.005, 0.16, 16)
"""The coarse grid (m) that starts the first call after `reset` (theta = 0, r at its prior): heights
26 % apart, centred (p_y converges from 0 in a step or two)."""
TASK_SEGMENTS = {"none": ("upper_arm", "forearm"), "gown": ("upper_arm", "forearm"),
                 "wet_cloth": ("upper_arm", "forearm", "thigh", "shin")}
"""The limb segments each cover's task runs along (dressing: the arm; bathing: the arm and the leg)."""


def radius_prior(cover: str) -> tuple[float, float]:
    """Mean and standard deviation (m) of the limb radius under `cover`: over every person in
    `capsim.world.human.PERSON_NAMES` and the segments the cover's task senses (`TASK_SEGMENTS`)."""
    if cover not in TASK_SEGMENTS:
        raise ValueError(f"unknown cover {cover!r}; expected one of {', '.join(TASK_SEGMENTS)}")
    people = [human.get_person(name) for name in human.PERSON_NAMES]
    radii = np.array([getattr(p, f"{segment}_radius") for p in people for segment in TASK_SEGMENTS[cover]])
    return float(radii.mean()), float(radii.std())


class Likelihood:
    """MAP pose from the reading window under the fast path and the readout model (module docstring)."""

    name = "likelihood"
    normalisation = None

    def __init__(self, sensor: Sensor, readout: ReadoutConfig | None = None, *, iterations: int = 3,
                 first_iterations: int = 5):
        if iterations < 1 or first_iterations < 1:
            raise ValueError("iterations and first_iterations must be at least 1")
        self.sensor = sensor
        self.readout = ReadoutConfig() if readout is None else readout
        self.iterations, self.first_iterations = int(iterations), int(first_iterations)
        mean, std = radius_prior(sensor.cover)
        self.radius_mean, self.radius_std = mean, std
        self._shifts = np.vstack([np.zeros(5), np.diag(STEPS)])
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next call starts from the grid, as at the start of a trial."""
        self.state: np.ndarray | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._damping = DAMPING

    def readings(self, states: np.ndarray) -> np.ndarray:
        """Mean counts (N, 6) of the straight limb at states (N, 5) = (p_y, p_z, theta_y, theta_z, r)."""
        states = np.asarray(states, dtype=float)
        y, radius = states[:, :4], states[:, 4]
        # `ceiling.straight_limb` with a radius per row: its axis lies one radius below the limb frame's origin
        capsules = ceiling.straight_limb(y, 0.0)
        down = -radius[:, None] * geometry.label_pose(y)[:, 2, :3]
        capsules[:, 0, 0:3] += down
        capsules[:, 0, 3:6] += down
        capsules[:, 0, 6] = radius
        return ceiling.mean_counts(self.sensor, capsules, self.readout)

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray:
        """y_hat (4,) from a window (50, 6) of counts; `truth` is not read."""
        window = np.asarray(window, dtype=float)
        if window.shape != (WINDOW, N_CHANNELS):
            raise ValueError(f"window must have shape ({WINDOW}, {N_CHANNELS}), got {window.shape}")
        if not np.all(np.isfinite(window)):
            raise ValueError("window must be finite, got NaN or inf")
        z = window.mean(axis=0)
        if self.state is None:
            start, anchor_std, iterations = self._grid(z), None, self.first_iterations
        else:
            start, anchor_std, iterations = self.state, MOTION_STD, self.iterations
        self.state = self._solve(z, start, anchor_std, iterations)
        return self.state[:4].copy()

    def _whitener(self, m: np.ndarray) -> np.ndarray:
        """Inverse Cholesky factors (..., 6, 6) of the window-mean covariance at mean counts m (..., 6)."""
        cov = ceiling.window_covariance(m, self.readout, WINDOW)
        return np.linalg.inv(np.linalg.cholesky(cov))

    def _grid(self, z: np.ndarray) -> np.ndarray:
        """The grid state (5,) whose readings fit z best."""
        p_y, p_z = np.meshgrid(GRID_P_Y, GRID_P_Z, indexing="ij")
        states = np.column_stack([p_y.ravel(), p_z.ravel(), np.zeros((p_y.size, 2)),
                                  np.full(p_y.size, self.radius_mean)])
        residual = self._whitener(z) @ (z - self.readings(states)).T
        return states[np.argmin(np.square(residual).sum(axis=0))]

    def _values(self, x: np.ndarray) -> np.ndarray:
        """Readings (6, 6) at state x and its forward-difference neighbours: one fast-path batch, kept
        for the next call, which starts where this one ended."""
        if self._last is None or not np.array_equal(self._last[0], x):
            self._last = (x, self.readings(x + self._shifts))
        return self._last[1]

    def _evaluate(self, x: np.ndarray, z: np.ndarray, anchor: np.ndarray, anchor_std: np.ndarray | None
                  ) -> tuple[float, np.ndarray, np.ndarray]:
        """Cost, whitened residual (6 + priors,) and its Jacobian at state x."""
        values = self._values(x)
        w = self._whitener(values[0])
        residual = w @ (z - values[0])
        jac = -(w @ ((values[1:] - values[0]) / STEPS[:, None]).T)  # d residual / dx (6, 5)
        prior_std = np.full(5, np.inf) if anchor_std is None else anchor_std.copy()
        prior_mean = anchor.copy()
        # the radius prior combines with the anchor's: one Gaussian of the summed precisions
        precision = 1.0 / prior_std[4] ** 2 + 1.0 / self.radius_std**2
        prior_mean[4] = (anchor[4] / prior_std[4] ** 2 + self.radius_mean / self.radius_std**2) / precision
        prior_std[4] = precision**-0.5
        residual = np.concatenate([residual, (x - prior_mean) / prior_std])
        jac = np.vstack([jac, np.diag(1.0 / prior_std)])
        return float(residual @ residual), residual, jac

    def _solve(self, z: np.ndarray, start: np.ndarray, anchor_std: np.ndarray | None, iterations: int
               ) -> np.ndarray:
        """Levenberg-Marquardt from `start` on the whitened residuals, anchored at `start`."""
        x = np.clip(start, LOWER, UPPER - STEPS)
        cost, residual, jac = self._evaluate(x, z, start, anchor_std)
        damping = self._damping
        for _ in range(iterations):
            normal = jac.T @ jac
            step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -jac.T @ residual)
            candidate = np.clip(x + step, LOWER, UPPER - STEPS)
            if ceiling.limb_clearance(candidate[:4], candidate[4]) < MIN_CLEARANCE:
                damping *= 10.0  # a step into the limb: a shorter one
                continue
            new_cost, new_residual, new_jac = self._evaluate(candidate, z, start, anchor_std)
            if new_cost <= cost:
                x, cost, residual, jac = candidate, new_cost, new_residual, new_jac
                damping = max(damping / 10.0, DAMPING)
            else:
                damping *= 10.0
        self._damping = min(damping, 1e6)
        return x
