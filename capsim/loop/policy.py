"""Algorithm 2's controller: the paper's PD law on an estimator's output.

The `ContourPolicy` maps a reading window to an action: an estimate y_hat = (p_y, p_z,
theta_y, theta_z) from the window, e = y_desired - y_hat and u = Kp e + Kd de/dt, with the
paper's gains (`STATIC_GAINS`, `MOTION_GAINS`) and targets (5 cm above the arm for dressing,
1 cm for bathing). What an action does to the robot is `capsim.loop.follow`'s.

What a real implementation of the paper's law needs (`LoopOptions`, each can be switched off
for an ablation):

- Anti-windup (`anti_windup`, applied by `capsim.loop.follow.Follower`, whose docstring has the
  band): the integrated target is held within 1 cm and 0.1 rad of the measured pose, so steps
  the compliant arm could not make are not added up. Off: no band.
- A derivative that does not amplify tick-to-tick noise (`rate_filter`). The estimate at a tick
  is computed from the last 0.5 s of readings (h = 50), so it carries no information on faster
  changes; de/dt is the least-squares slope of the errors over the last h / tau = 5 ticks
  (0.5 s), which has 1 / sqrt(sum (t - t_mean)^2) = 3.2 / s of noise gain against 14 / s for the
  difference of two ticks (sqrt(2) / 0.1 s). Off: the difference of consecutive errors.
- The commanded label within the training range (`limit_to_range`). The network was trained on
  S (p_y in [-10, 10] cm, p_z in [0, 15] cm, theta_y and theta_z in [-pi/8, pi/8]) and its
  outputs outside it are extrapolation, so the commanded label y_hat + u is clipped to S (in the
  limb frame, where S is defined: a clamp of the heading around the start would forbid the
  paper's 30 deg turn at the elbow and the 90 deg of the bathing arm). Off: no clipping.
- A force stop that looks ahead (`rate_aware_stop`): the paper stops at the force threshold; a
  limb pushed into the tool gets there faster than a stop can act, so the stop also trips on the
  force predicted one control period ahead from its rate (`capsim.world.control.ForceMonitor`). Off:
  the paper's plain threshold.

The estimators the law runs on (`PoseEstimator`) are in `capsim.learning.estimators`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capsim.constants import (
    CONTROL_PERIOD,
    SAMPLE_RATE_HZ,
    TARGET_HIGH,
    TARGET_LOW,
    WINDOW,
)
from capsim.learning.estimators import PoseEstimator

__all__ = [
    "BATHING_TARGET",
    "DRESSING_TARGET",
    "LOOP_OPTIONS",
    "MOTION_GAINS",
    "RATE_TICKS",
    "STATIC_GAINS",
    "ContourPolicy",
    "Gains",
    "LoopOptions",
]

DRESSING_TARGET = np.array([0.0, 0.05, 0.0, 0.0])
"""y_desired for dressing (m, m, rad, rad)."""
BATHING_TARGET = np.array([0.0, 0.01, 0.0, 0.0])
"""y_desired for bathing (m, m, rad, rad)."""
RATE_TICKS = WINDOW // round(SAMPLE_RATE_HZ * CONTROL_PERIOD)
"""Ticks over which the error's slope is fitted (0.5 s, one estimate window)."""


@dataclass(frozen=True)
class LoopOptions:
    """What the closed loop adds to the paper's PD law (module docstring); all on by default."""

    anti_windup: bool = True
    """The target stays within MAX_LEAD and MAX_LEAD_ANGLE of the measured sensor pose."""
    rate_filter: bool = True
    """de/dt is the least-squares slope of the errors over the last 0.5 s (5 ticks)."""
    limit_to_range: bool = True
    """The commanded label y_hat + u is clipped to the training range S."""
    rate_aware_stop: bool = True
    """The force stop also trips on the force predicted 0.1 s ahead from its rate
    (`capsim.world.control.ForceMonitor`, applied by `capsim.loop.follow.Follower`). Off: the paper's plain threshold."""

    @classmethod
    def without(cls, *names: str) -> LoopOptions:
        """The default options with the named ones switched off."""
        unknown = [n for n in names if n not in LOOP_OPTIONS]
        if unknown:
            raise ValueError(f"unknown loop option {unknown[0]!r}; expected one of {', '.join(LOOP_OPTIONS)}")
        return cls(**{n: False for n in names})


LOOP_OPTIONS = ("anti_windup", "rate_filter", "limit_to_range", "rate_aware_stop")


@dataclass(frozen=True)
class Gains:
    """The PD gains, diagonal, in the order (p_y, p_z, theta_y, theta_z)."""

    kp: tuple[float, float, float, float]
    """Proportional gain (dimensionless: fraction of the error stepped per control period)."""
    kd: tuple[float, float, float, float]
    """Derivative gain (s): multiplies de/dt."""


STATIC_GAINS = Gains(kp=(0.025, 0.025, 0.1, 0.1), kd=(0.0125, 0.0125, 0.025, 0.025))
MOTION_GAINS = Gains(kp=(0.2, 0.2, 0.1, 0.1), kd=(0.0125, 0.0125, 0.025, 0.025))
"""The paper's gains for the trials with human motion."""


class ContourPolicy:
    """The PD law of Algorithm 2 on an estimator's output: u = Kp e + Kd de/dt, e = y_desired - y_hat.

    de/dt is the least-squares slope of the last RATE_TICKS errors (with `options.rate_filter`;
    else the difference of consecutive errors) over the control period, 0 on the first call.
    With `options.limit_to_range`, u is cut so that y_hat + u stays in S.
    """

    def __init__(self, estimator: PoseEstimator, gains: Gains, desired: np.ndarray, period: float = CONTROL_PERIOD,
                 options: LoopOptions = LoopOptions()):
        self.estimator = estimator
        self.kp, self.kd = np.array(gains.kp, dtype=float), np.array(gains.kd, dtype=float)
        self.desired = np.array(desired, dtype=float)
        self.period = float(period)
        self.options = options
        self._errors: list[np.ndarray] = []

    def reset(self) -> None:
        """Forget the previous errors."""
        self._errors = []

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, y_hat) for a reading window (50, 6) and the true label (4,)."""
        estimate = np.asarray(self.estimator(window, truth), dtype=float)
        self._errors = [*self._errors[-(RATE_TICKS - 1):], self.desired - estimate]
        action = self.kp * self._errors[-1] + self.kd * self._rate()
        if self.options.limit_to_range:
            action = np.clip(estimate + action, TARGET_LOW, TARGET_HIGH) - estimate
        return action, estimate

    def _rate(self) -> np.ndarray:
        errors = np.array(self._errors if self.options.rate_filter else self._errors[-2:])
        if len(errors) < 2:
            return np.zeros(4)
        t = self.period * (np.arange(len(errors)) - 0.5 * (len(errors) - 1))
        return t @ errors / (t @ t)
