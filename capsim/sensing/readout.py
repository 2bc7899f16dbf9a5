"""Teensy 3.2 touchRead readout: capacitance (farads) to the integer counts the board reports.

The Teensy's touch-sensing module charges a pin against a 1 pF internal reference and reports
roughly 50 counts per pF ("approx pF * 50" in the firmware, 0.02 pF per count) in a 16-bit
counter. The capacitance given here is what touchRead sees, stray pin + trace capacitance
included (6-12 pF, so bare pins read a few hundred counts). Frame t, channel k reports

    counts[t, k] = clip(round(g * C[t, k] * (1 + gain[t]) + drift[t, k] + noise[t, k] + w_k * emi[t]), 0, 65535)

with g = counts_per_farad, noise white and Gaussian per pin, and two slow Ornstein-Uhlenbeck
drifts: `gain`, one relative drift common to all pins (the module's reference and current
sources, which every channel is measured against, and the board temperature that all the pin
strays share), so it moves each pin in proportion to its own capacitance; and `drift`, a smaller
independent drift per pin (what differs between the pins' strays). emi is a common interference
source that is non-zero only during bursts arriving as a Poisson process; w_k is the pin's
coupling to that source. Channel k is electrode k of `capsim.sensing.sensor` (row-major order); the six
channels are scanned one after another in each frame (`ReadoutConfig.scan_times`). Drifts and
EMI are sampled once per frame.

No baseline is subtracted: the paper's network reads the raw counts of the last 50 samples, and
its method takes no reference reading before a trial (the predecessor's height model subtracted a
baseline; this paper's Algorithm 1 and 2 do not mention one).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy.signal import lfilter

from capsim.constants import N_CHANNELS, SAMPLE_RATE_HZ

# Independent random streams, one per process, so that a batch of frames draws exactly the
# numbers that the same frames read one at a time draw.
_NOISE, _DRIFT, _ARRIVALS, _DURATIONS, _EMI, _GAIN = range(6)


def _per_pin(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(v) for v in np.ravel(np.asarray(values, dtype=float)))
    if len(out) != N_CHANNELS:
        raise ValueError(f"{name} needs one value per channel ({N_CHANNELS}), got {len(out)}")
    if not all(math.isfinite(v) and v >= 0 for v in out):
        raise ValueError(f"{name} must be finite and non-negative, got {out}")
    return out


@dataclasses.dataclass(frozen=True)
class ReadoutConfig:
    """Parameters of the touchRead readout; counts are touchRead units, times in seconds."""

    counts_per_farad: float = 5e13
    """Gain [counts/F]: 50 counts per pF, the firmware's "approx pF * 50"."""

    sample_rate_hz: float = dataclasses.field(default=SAMPLE_RATE_HZ, init=False)
    """Frame rate [Hz]: all six channels once per frame (the paper samples at 100 Hz). Fixed: the
    collection and the follower sample at `capsim.constants.SAMPLE_RATE_HZ`."""

    noise_std_counts: tuple[float, ...] = (0.2, 0.35, 0.5, 0.65, 0.8, 1.0)
    """White-noise standard deviation of each channel [counts], before rounding. Pins differ
    (pad, trace length); the default spreads the six pins over the 0.2-1 count range of quiet
    pins, an assumption rather than a measurement of one board. `noisy()` reaches 8.5 counts."""

    drift_std_counts: float = 0.1
    """Stationary standard deviation of each pin's own baseline drift [counts], independent
    between pins. The pins sit on one die and one board at one temperature, so most of a
    temperature drift is common (`gain_drift_std`); what differs is each pin's pad and trace
    stray (6-12 pF) through the board dielectric, whose permittivity moves by a few hundred ppm
    per degree: 8 pF x 3e-4 / K x 1 K ~ 0.0024 pF ~ 0.1 count for the degree a room drifts over
    minutes (an order-of-magnitude argument, not a measurement of one board). The limb adds
    only ~2 counts at the dressing height of 5 cm, less to the differences between electrodes
    that carry p_y and the angles, so this part limits the angles
    (experiments/results/information_ceiling.md)."""

    gain_drift_std: float = 1e-3
    """Stationary standard deviation of the drift common to all pins, as a fraction of each pin's
    reading [dimensionless]. touchRead counts the electrode's charge cycles against the module's
    internal reference (1 pF) and current sources, which every channel shares; their temperature
    coefficients do not cancel, at the order of 0.1 % per degree for on-chip capacitors and
    current sources, and a room holds its temperature to about a degree over the minutes of a
    run: 1e-3, i.e. ~0.5-0.7 count on a 500-700 count pin. Common to all pins and proportional
    to each, it moves the six readings along one direction, which carries little of the pose."""

    drift_time_constant_s: float = 300.0
    """Correlation time of both drifts [s]: a board in air follows room and self-heating
    temperature over minutes."""

    emi_rate_hz: float = 0.0
    """Mean arrival rate of EMI bursts [1/s]; 0 (the default) disables EMI. The sensor has no
    active shielding, so motors, switching supplies and radios nearby disturb it."""

    emi_duration_s: tuple[float, float] = (0.01, 0.1)
    """Range [s] of a burst's duration, drawn uniformly; a burst lasts at least one frame."""

    emi_amplitude_counts: float = 30.0
    """Standard deviation [counts] of the common EMI source during a burst, drawn afresh each
    frame (broadband interference aliased by the scan); tens of counts, as large as the signal
    of a limb 0.5-1 cm away."""

    emi_coupling: tuple[float, ...] = (1.0,) * N_CHANNELS
    """Coupling of each pin to the common EMI source [dimensionless]; 1 passes it in full."""

    max_counts: int = 65535
    """Saturation of the 16-bit counter [counts]; readings are also clipped at 0."""

    def __post_init__(self) -> None:
        for name in ("counts_per_farad", "drift_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and positive, got {value}")
        for name in ("drift_std_counts", "gain_drift_std", "emi_rate_hz", "emi_amplitude_counts"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and non-negative, got {value}")
        for name in ("noise_std_counts", "emi_coupling"):
            object.__setattr__(self, name, _per_pin(name, getattr(self, name)))
        durations = tuple(float(v) for v in np.ravel(np.asarray(self.emi_duration_s, dtype=float)))
        if len(durations) != 2 or not (0 < durations[0] <= durations[1] < math.inf):
            raise ValueError(f"emi_duration_s must be (min, max) with 0 < min <= max, got {durations}")
        object.__setattr__(self, "emi_duration_s", durations)
        if int(self.max_counts) != self.max_counts or self.max_counts <= 0:
            raise ValueError(f"max_counts must be a positive integer, got {self.max_counts}")

    @classmethod
    def ideal(cls) -> ReadoutConfig:
        """No noise, no drift, no EMI: only the gain, rounding and saturation remain."""
        return cls(noise_std_counts=(0.0,) * N_CHANNELS, drift_std_counts=0.0, gain_drift_std=0.0, emi_rate_hz=0.0)

    @classmethod
    def noisy(cls) -> ReadoutConfig:
        """Noisy pins spanning the paper's 0.2-8.5 count range up to its worst pin."""
        return cls(noise_std_counts=(0.5, 1.5, 3.0, 4.5, 6.5, 8.5))

    def scan_times(self, t0: float, n: int) -> np.ndarray:
        """(n, 6) times [s] at which n frames from t0 read each channel.

        touchRead measures one channel at a time, back to back, so in frame j channel k is read at
        t0 + j / f + k / (6 f) with f = sample_rate_hz (k / 600 s at 100 Hz).
        """
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0}")
        if int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n}")
        frames = np.arange(int(n))[:, None] / self.sample_rate_hz
        channels = np.arange(N_CHANNELS)[None, :] / (N_CHANNELS * self.sample_rate_hz)
        return t0 + frames + channels


def _validated_capacitance(capacitance: np.ndarray, shape: str, ndim: int) -> np.ndarray:
    c = np.asarray(capacitance, dtype=float)
    if c.ndim != ndim or c.shape[-1] != N_CHANNELS:
        raise ValueError(f"capacitance must have shape {shape}, one value per electrode, got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("capacitance must be finite, got NaN or inf")
    if np.any(c < 0):
        raise ValueError(f"capacitance must be non-negative farads, got minimum {c.min():.3g}")
    return c


class Teensy:
    """A seeded touchRead readout with state (drift, ongoing EMI burst) carried across frames.

    `read` takes one frame, `read_batch` many; a batch returns exactly what reading its frames one
    by one returns. Same config and seed, same counts. A Generator seed is drawn from once.
    """

    def __init__(self, config: ReadoutConfig, seed: int | np.random.Generator) -> None:
        if isinstance(seed, np.random.Generator):
            self._entropy = int(seed.integers(2**63))
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
            self._entropy = int(seed)
        else:
            raise ValueError(f"seed must be a non-negative int or a numpy Generator, got {seed!r}")
        self._config = config
        self._drift_decay = math.exp(-1.0 / (config.sample_rate_hz * config.drift_time_constant_s))
        self._drift_std = np.array([config.gain_drift_std, *(config.drift_std_counts,) * N_CHANNELS])
        self.reset()

    @property
    def config(self) -> ReadoutConfig:
        return self._config

    def reset(self) -> None:
        """Return to the state just after construction: the same seed gives the same counts again."""
        self._rngs = [np.random.default_rng([self._entropy, stream]) for stream in range(6)]
        self.redraw_drift()
        self._burst_frames_left = 0

    def redraw_drift(self) -> None:
        """Put both drifts in a fresh state drawn from their stationary distribution (the next
        frame starts there), as a board read at another time would be."""
        # Filter state a * x[-1], with x[-1] drawn from the stationary distribution; column 0 is
        # the common gain drift, columns 1-6 the pins' own.
        self._drift_state = self._drift_decay * self._drift_std * self._draws((1, N_CHANNELS + 1))

    def _draws(self, shape: tuple[int, int]) -> np.ndarray:
        """Standard normals for the drifts: the gain column from its own stream, so the pins' draws
        are those of a readout without a gain drift."""
        return np.column_stack([self._rngs[_GAIN].standard_normal(shape[0]),
                                self._rngs[_DRIFT].standard_normal((shape[0], shape[1] - 1))])

    def read(self, capacitance: np.ndarray) -> np.ndarray:
        """Counts (6,) int64 for one frame of capacitances (6,) in farads."""
        c = _validated_capacitance(capacitance, "(6,)", ndim=1)
        return self._counts(c[None, :])[0]

    def read_batch(self, capacitance: np.ndarray) -> np.ndarray:
        """Counts (T, 6) int64 for T consecutive frames of capacitances (T, 6) in farads."""
        return self._counts(_validated_capacitance(capacitance, "(T, 6)", ndim=2))

    def _counts(self, c: np.ndarray) -> np.ndarray:
        cfg = self.config
        noise = self._rngs[_NOISE].standard_normal(c.shape) * np.asarray(cfg.noise_std_counts)
        drift = self._drift(len(c))
        raw = c * cfg.counts_per_farad * (1.0 + drift[:, :1]) + drift[:, 1:] + noise + self._emi(len(c))
        return np.clip(np.rint(raw), 0, cfg.max_counts).astype(np.int64)

    def _drift(self, n: int) -> np.ndarray:
        """(n, 7) Ornstein-Uhlenbeck drifts, exactly discretised: x[t] = a x[t-1] + kick * N(0, 1);
        column 0 the common relative gain, columns 1-6 the pins' own counts."""
        kicks = self._drift_std * math.sqrt(1.0 - self._drift_decay**2) * self._draws((n, N_CHANNELS + 1))
        drift, self._drift_state = lfilter([1.0], [1.0, -self._drift_decay], kicks, axis=0, zi=self._drift_state)
        return drift

    def _emi(self, n: int) -> np.ndarray:
        """Common EMI source times the per-pin coupling, (n, 6)."""
        cfg = self.config
        if cfg.emi_rate_hz == 0:
            return np.zeros((n, N_CHANNELS))
        arrivals = self._rngs[_ARRIVALS].poisson(cfg.emi_rate_hz / cfg.sample_rate_hz, n)
        durations = self._rngs[_DURATIONS].uniform(*cfg.emi_duration_s, arrivals.sum())
        starts = np.repeat(np.arange(n), arrivals)
        lengths = np.maximum(1, np.ceil(durations * cfg.sample_rate_hz)).astype(np.int64)
        # ends[t]: first frame after every burst that started at or before frame t.
        ends = np.full(n, self._burst_frames_left, dtype=np.int64)
        np.maximum.at(ends, starts, starts + lengths)
        ends = np.maximum.accumulate(ends)
        active = ends > np.arange(n)
        if n:
            self._burst_frames_left = max(int(ends[-1]) - n, 0)
        source = self._rngs[_EMI].standard_normal(n) * cfg.emi_amplitude_counts * active
        return source[:, None] * np.asarray(cfg.emi_coupling)


def counts_to_capacitance(counts: np.ndarray, config: ReadoutConfig) -> np.ndarray:
    """Capacitance [F] whose mean reading is `counts` (the inverse gain; noise and drift have zero
    mean). Linear, so differences of counts map to differences of capacitance."""
    k = np.asarray(counts, dtype=float)
    if not np.all(np.isfinite(k)):
        raise ValueError("counts must be finite, got NaN or inf")
    return k / config.counts_per_farad
