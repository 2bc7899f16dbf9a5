"""A sensor-fault monitor: is each reading one that a working sensor over a person could give?

The follower (`capsim.loop.follow.Follower`) hands it every frame of counts as it is read (100 Hz)
and every estimate (10 Hz). It knows the sensor's calibration, as a real system would after a
reading away from the person at power-up: the free-space counts of each pin
(`free_space`, from the sensor model and the readout gain) and each pin's noise (the readout's
`noise_std_counts`); and, for a trained estimator, the per-channel normalisation of its
training set. Checks, in the order they are tried each frame (`CHECKS`):

============= =================================================================================
range         a reading below the free-space count by more than `below_free_space` (a grounded
              limb only raises a pin's capacitance, and the drifts move it by about a count), or
              above it by more than `max_increase` (more than a limb pressed on the sensor adds),
              or at the 16-bit full scale: dropout, saturation, a large baseline jump
rate          one pin's frame-to-frame change departs from the median change of all six by more
              than `max_step` counts (a limb moves every pin's reading together and by at most a
              few counts in 10 ms): a baseline step, a glitch; or the median change itself exceeds
              `max_common_step` (common-mode interference)
stuck         a pin repeats the same count for as many frames as its noise makes that less
              likely than `stuck_probability` (1.25 s for the 0.35-count pin 1, longer for
              quieter pins; at least `min_stuck_frames`)
training      a reading further than `max_training_z` standard deviations from the mean of the
              estimator's training set (only with a trained estimator's normalisation)
estimate      the estimate outside the training range S widened by `estimate_margin` of its
              width on each side, for `estimate_ticks` ticks in a row (`capsim.constants`'
              TARGET_LOW / TARGET_HIGH), or not finite
============= =================================================================================

The first failed check is the `Detection` (time, check, electrode, a message); the monitor
latches it. Thresholds are set so that no fault-free trial of any scenario, with the ground truth
or the shipped models, trips one (experiments/results/fault_table.md gives the fault-free check;
tests/test_monitor.py the thresholds' margins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from capsim.constants import N_CHANNELS, TARGET_HIGH, TARGET_LOW

__all__ = ["CHECKS", "Detection", "MonitorConfig", "SensorMonitor"]

CHECKS = ("range", "rate", "stuck", "training", "estimate")
FULL_SCALE = 65535


@dataclass(frozen=True)
class MonitorConfig:
    """Thresholds of the checks (module docstring); counts unless stated."""

    below_free_space: float = 15.0
    """How far below its free-space count a pin may read (drift and noise are ~1 count)."""
    max_increase: float = 150.0
    """How far above its free-space count a pin may read: a limb pressed on the bare plate adds
    ~35-50 counts, the wet cloth in contact somewhat more; three times that is implausible."""
    max_step: float = 12.0
    """Largest departure of one pin's frame-to-frame change from the median change (8 standard
    deviations of the difference of two frames of the noisiest, 1-count pin)."""
    max_common_step: float = 25.0
    """Largest median frame-to-frame change of the six pins."""
    stuck_probability: float = 1e-9
    """A pin is stuck once noise alone would have repeated its count with less than this probability."""
    min_stuck_frames: int = 50
    """At least one window (0.5 s) of identical counts."""
    max_stuck_frames: int = 3000
    """At most 30 s: a pin quieter than that is not checked for sticking."""
    max_training_z: float = 40.0
    """Standard deviations from the training set's mean reading (its spread is 2-4 counts)."""
    estimate_margin: float = 0.5
    """Fraction of S's width by which an estimate may leave S."""
    estimate_ticks: int = 3
    """Ticks in a row an estimate must be outside before it counts."""


@dataclass(frozen=True)
class Detection:
    """A detected sensor fault."""

    time: float
    """Scene time (s) of the frame or tick that failed."""
    check: str
    """One of CHECKS."""
    electrode: int | None
    """The pin, where one is to blame."""
    message: str


def stuck_frames(noise_std: float, probability: float) -> float:
    """Frames of one repeated count after which noise of `noise_std` counts would have moved it
    with probability 1 - `probability` (inf for a noiseless pin)."""
    if noise_std <= 0.0:
        return math.inf
    same = float(erf(0.5 / (noise_std * math.sqrt(2.0))))  # the likeliest count's probability, at most
    return 1.0 + math.log(probability) / math.log(same) if same < 1.0 else math.inf


class SensorMonitor:
    """Checks every frame and estimate of one trial (module docstring).

    Arguments: `free_space` (6,) counts of each pin with no limb near; `noise_std` (6,) counts of
    each pin's noise; `training` (mean (6,), std (6,)) counts of the estimator's training set, or
    None; `config` the thresholds.
    """

    def __init__(self, free_space: np.ndarray, noise_std: np.ndarray, training: tuple[np.ndarray, np.ndarray] | None = None,
                 config: MonitorConfig = MonitorConfig()) -> None:
        self.free_space = np.asarray(free_space, dtype=float).reshape(N_CHANNELS)
        self.config = config
        self.training = None if training is None else tuple(np.asarray(a, dtype=float).reshape(N_CHANNELS)
                                                            for a in training)
        frames = [stuck_frames(s, config.stuck_probability) for s in np.asarray(noise_std, dtype=float).reshape(N_CHANNELS)]
        self.stuck_frames = np.array([max(config.min_stuck_frames, math.ceil(f)) for f in frames], dtype=float)
        self.stuck_frames[self.stuck_frames > config.max_stuck_frames] = math.inf
        width = TARGET_HIGH - TARGET_LOW
        self._low, self._high = TARGET_LOW - config.estimate_margin * width, TARGET_HIGH + config.estimate_margin * width
        self.detection: Detection | None = None
        self._previous: np.ndarray | None = None
        self._repeats = np.zeros(N_CHANNELS)
        self._outside = 0

    @property
    def tripped(self) -> bool:
        return self.detection is not None

    def frames(self, times: np.ndarray, counts: np.ndarray) -> Detection | None:
        """Check frames (T, 6) read at scene times (T,); returns the detection, if any so far."""
        for t, row in zip(np.asarray(times, dtype=float), np.asarray(counts, dtype=float)):
            if self.detection is not None:
                break
            self._frame(float(t), row)
        return self.detection

    def estimate(self, time: float, estimate: np.ndarray) -> Detection | None:
        """Check one estimate (4,) at scene time `time`; returns the detection, if any so far."""
        if self.detection is not None:
            return self.detection
        y = np.asarray(estimate, dtype=float)
        if not np.all(np.isfinite(y)):
            return self._trip(time, "estimate", None, f"estimate not finite: {y}")
        outside = (y < self._low) | (y > self._high)
        self._outside = self._outside + 1 if outside.any() else 0
        if self._outside >= self.config.estimate_ticks:
            k = int(np.argmax(outside))
            names = ("p_y", "p_z", "theta_y", "theta_z")
            return self._trip(time, "estimate", None,
                              f"estimate {names[k]} = {y[k]:.3g} outside [{self._low[k]:.3g}, {self._high[k]:.3g}] "
                              f"for {self._outside} ticks")
        return None

    def _trip(self, time: float, check: str, electrode: int | None, message: str) -> Detection:
        self.detection = Detection(float(time), check, electrode, message)
        return self.detection

    def _frame(self, t: float, row: np.ndarray) -> None:
        cfg = self.config
        rise = row - self.free_space
        bad = (rise < -cfg.below_free_space) | (rise > cfg.max_increase) | (row >= FULL_SCALE)
        if bad.any():
            k = int(np.argmax(bad))
            self._trip(t, "range", k, f"electrode {k} reads {row[k]:.0f} counts, free space {self.free_space[k]:.0f}; "
                       f"plausible {self.free_space[k] - cfg.below_free_space:.0f}-{self.free_space[k] + cfg.max_increase:.0f}")
            return
        if self._previous is not None:
            step = row - self._previous
            ordered = np.sort(step)  # the median, without np.median's overhead on six values
            common = float(0.5 * (ordered[(len(ordered) - 1) // 2] + ordered[len(ordered) // 2]))
            alone = np.abs(step - common)
            if abs(common) > cfg.max_common_step:
                self._trip(t, "rate", None, f"all electrodes jumped by {common:+.0f} counts in one frame")
                return
            if alone.max() > cfg.max_step:
                k = int(np.argmax(alone))
                self._trip(t, "rate", k, f"electrode {k} jumped by {step[k]:+.0f} counts in one frame, "
                           f"the others by {common:+.0f}")
                return
            self._repeats = np.where(step == 0.0, self._repeats + 1, 0)
            stuck = self._repeats + 1 >= self.stuck_frames
            if stuck.any():
                k = int(np.argmax(stuck))
                self._trip(t, "stuck", k, f"electrode {k} has read {row[k]:.0f} counts for {self._repeats[k] + 1:.0f} "
                           "frames in a row")
                return
        self._previous = row
        if self.training is not None:
            z = np.abs(row - self.training[0]) / self.training[1]
            if z.max() > cfg.max_training_z:
                k = int(np.argmax(z))
                self._trip(t, "training", k, f"electrode {k} reads {row[k]:.0f} counts, {z[k]:.0f} standard deviations "
                           "from the estimator's training set")
