"""Fault injection: a broken sensor or a sudden human motion during a trial, seeded and named.

A fault is written `NAME[:key=value,...]` (the `--fault` flag of `python -m capsim.evaluate`,
the `faults` option of the gymnasium environments), e.g. `dropout:electrode=1,at=5`. Times are
seconds after the start of the traverse (after the first 0.5 s window); `duration` is how long
the fault lasts (default: to the end of the trial). Electrodes are numbered 0-5 in
`capsim.sensing.layout` order (row-major); `electrode=all` hits every channel.

=========== ======================================================================== ==============
name        what it does                                                             size (default)
=========== ======================================================================== ==============
dropout     the channel reads `size` counts: a lost connection that the board        0 counts
            reports as 0 (an open pin, a broken trace, a pulled connector)
stuck       the channel repeats the last reading before `at` (a frozen ADC or        -
            a hung scan)
saturate    the channel reads 16-bit full scale, 65535 (a pin shorted or the         -
            charge cycle timing out)
emi         bursts of common-mode interference on the channels: Poisson arrivals at  200 counts
            `rate` per second (default 5), each lasting 10-100 ms, the source drawn
            afresh each frame with standard deviation `size`
drift-step  the channel's baseline jumps by `size` counts and stays there (a         30 counts
            connector or stray that shifts, moisture on a pad)
jerk        the limb moves by `size` metres within `duration` (default 0.4 s) and    0.06 m
            stays there, along `direction`: toward (default; from the limb to the
            sensor at the onset, i.e. straight into the tool), away, up, down or
            side (horizontal, across the sensor's x axis)
=========== ======================================================================== ==============

Defaults: `electrode` 1 (all for emi), `at` 5 s. The sensor faults act on the Teensy's counts as
the follower reads them (`SensorFaults.apply`, after the readout and its own noise); the jerk acts
on the scene, through `capsim.world.scene.Scene.limb_offset` (the scripted limb plus a displacement, so
the limb's mocap capsules push the tool as the script does). Each fault draws from its own
random stream, a function of the trial's seed and the fault's position in the list.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from capsim.constants import N_CHANNELS

__all__ = ["FAULT_NAMES", "JERK_DURATION", "SENSOR_FAULTS", "Fault", "FaultError", "Jerk", "SensorFaults",
           "parse_fault", "parse_faults"]

SENSOR_FAULTS = ("dropout", "stuck", "saturate", "emi", "drift-step")
FAULT_NAMES = (*SENSOR_FAULTS, "jerk")
JERK_DIRECTIONS = ("toward", "away", "up", "down", "side")
FULL_SCALE = 65535
_KEYS = {"electrode", "at", "duration", "size", "rate", "direction"}
_DEFAULT_SIZE = {"dropout": 0.0, "emi": 200.0, "drift-step": 30.0, "jerk": 0.06}
JERK_DURATION = 0.4
"""A jerk's default duration (s): 6 cm in 0.4 s peaks at 0.28 m/s, inside what the force stop holds.
The stop trips within a physics step or two of contact, but the yielding arm needs 30-40 ms to take
the limb's speed; by then the limb overlaps the tool by about a centimetre and reaches its post, or a
second limb segment presses on it. In the fault table (three seeds, 24 trials a scenario) every limb
that met the tool at up to 0.38 m/s held; 6 cm in 0.3 s met it at 0.39-0.41 m/s in three
dressing-vertical trials (13-18 N), 6 cm in 0.2 s at 0.5-0.6 m/s in about a third of the dressing
trials (up to 48 N) (`experiments/results/fault_table.md`)."""


class FaultError(ValueError):
    """A fault specification that cannot be parsed or is out of range."""


@dataclass(frozen=True)
class Fault:
    """One fault (module docstring): what, on which channel, when, for how long, how big."""

    name: str
    """One of FAULT_NAMES."""
    electrode: int | None = 1
    """Channel 0-5, or None for all (the default for emi); ignored by jerk."""
    at: float = 5.0
    """Onset (s after the start of the traverse)."""
    duration: float = math.inf
    """How long it lasts (s); jerk: the time the displacement takes (default JERK_DURATION)."""
    size: float | None = None
    """Counts (dropout's reading, emi's amplitude, drift-step's jump) or metres (jerk); None: the default."""
    rate: float = 5.0
    """emi: burst arrivals per second."""
    direction: str = "toward"
    """jerk: toward, away, up, down or side."""

    def __post_init__(self) -> None:
        if self.name not in FAULT_NAMES:
            raise FaultError(f"unknown fault {self.name!r}; expected one of {', '.join(FAULT_NAMES)}")
        if self.electrode is not None and (isinstance(self.electrode, bool) or self.electrode not in range(N_CHANNELS)):
            raise FaultError(f"fault electrode must be 0-{N_CHANNELS - 1} or all, got {self.electrode!r}")
        if not (math.isfinite(self.at) and 0.0 <= self.at <= 1e4):
            raise FaultError(f"fault onset 'at' must be 0-10000 s after the start, got {self.at!r}")
        if self.name == "jerk" and self.duration == math.inf:
            object.__setattr__(self, "duration", JERK_DURATION)
        if not (self.duration > 0.0 and not math.isnan(self.duration)):
            raise FaultError(f"fault duration must be a positive number of seconds, got {self.duration!r}")
        if self.name == "jerk" and not self.duration <= 10.0:
            raise FaultError(f"a jerk's duration must be at most 10 s, got {self.duration!r}")
        if self.size is None:
            object.__setattr__(self, "size", _DEFAULT_SIZE.get(self.name, 0.0))
        size = self.size
        if self.name == "jerk" and not (math.isfinite(size) and 0.0 <= size <= 0.5):
            raise FaultError(f"a jerk's size must be 0-0.5 m, got {size!r}")
        if self.name in ("dropout", "emi") and not (math.isfinite(size) and 0.0 <= size <= FULL_SCALE):
            raise FaultError(f"{self.name} size must be 0-{FULL_SCALE} counts, got {size!r}")
        if self.name == "drift-step" and not (math.isfinite(size) and abs(size) <= FULL_SCALE):
            raise FaultError(f"drift-step size must be within +-{FULL_SCALE} counts, got {size!r}")
        if not (math.isfinite(self.rate) and 0.0 < self.rate <= 100.0):
            raise FaultError(f"emi rate must be 0-100 bursts per second, got {self.rate!r}")
        if self.direction not in JERK_DIRECTIONS:
            raise FaultError(f"jerk direction must be one of {', '.join(JERK_DIRECTIONS)}, got {self.direction!r}")

    @property
    def sensor(self) -> bool:
        """Whether it acts on the readings (else on the human)."""
        return self.name in SENSOR_FAULTS

    @property
    def end(self) -> float:
        """When it stops (s after the start)."""
        return self.at + self.duration

    def describe(self) -> str:
        """A one-line description, as parsed (the canonical NAME:key=value form)."""
        parts = [f"at={self.at:g}"]
        if self.name != "jerk":
            parts.insert(0, f"electrode={'all' if self.electrode is None else self.electrode}")
        if self.duration != math.inf:
            parts.append(f"duration={self.duration:g}")
        if self.name in _DEFAULT_SIZE:
            parts.append(f"size={self.size:g}")
        if self.name == "emi":
            parts.append(f"rate={self.rate:g}")
        if self.name == "jerk":
            parts.append(f"direction={self.direction}")
        return f"{self.name}:{','.join(parts)}"


def parse_fault(text: str) -> Fault:
    """`NAME[:key=value,...]` as a `Fault` (module docstring); FaultError on bad input."""
    if isinstance(text, Fault):
        return text
    name, _, rest = str(text).strip().partition(":")
    name = name.strip()
    if name not in FAULT_NAMES:
        raise FaultError(f"unknown fault {name!r}; expected one of {', '.join(FAULT_NAMES)}")
    values: dict = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in _KEYS:
            raise FaultError(f"bad fault parameter {item!r} in {text!r}; expected key=value with key in "
                             f"{', '.join(sorted(_KEYS))}")
        if key in values:
            raise FaultError(f"fault parameter {key!r} given twice in {text!r}")
        try:
            if key == "direction":
                values[key] = value
            elif key == "electrode":
                values[key] = None if value == "all" else int(value)
            else:
                values[key] = float(value)
        except ValueError:
            raise FaultError(f"fault parameter {key!r} needs a number, got {value!r}") from None
    if name == "emi":
        values.setdefault("electrode", None)
    return Fault(name, **values)


def parse_faults(texts: Iterable[str | Fault] | str | None) -> tuple[Fault, ...]:
    """Several faults: a list of specifications (or one, or None)."""
    if texts is None:
        return ()
    if isinstance(texts, (str, Fault)):
        texts = [texts]
    return tuple(parse_fault(t) for t in texts)


class SensorFaults:
    """The sensor faults of a trial, applied to the counts as they are read.

    `apply(times, counts)` takes one batch of frames: times (T,) in seconds after the start of the
    traverse and their counts (T, 6), and returns the faulty counts; frames must come in time
    order. `injected` lists the faults whose onset has passed (in order of onset), with the time
    of their first faulty frame in `onsets`.
    """

    def __init__(self, faults: Sequence[Fault], seed: int) -> None:
        self.faults = tuple(f for f in faults if f.sensor)
        self._rngs = [np.random.default_rng([int(seed), 7919, i]) for i in range(len(self.faults))]
        self._last = np.zeros(N_CHANNELS)
        self._stuck: dict[int, np.ndarray] = {}
        self._burst_until = [-math.inf] * len(self.faults)
        self.onsets: dict[int, float] = {}
        """Index in `faults` -> time (s after the start) of its first faulty frame."""

    @property
    def injected(self) -> list[Fault]:
        """The faults that have begun, by onset."""
        return [self.faults[i] for i in sorted(self.onsets, key=self.onsets.get)]

    def apply(self, times: np.ndarray, counts: np.ndarray) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        out = np.array(counts, dtype=np.int64, copy=True)
        for t, row in zip(times, out):
            clean = row.copy()
            for i, fault in enumerate(self.faults):
                if not (fault.at <= t < fault.end):
                    continue
                self.onsets.setdefault(i, float(t))
                pins = list(range(N_CHANNELS)) if fault.electrode is None else [fault.electrode]
                if fault.name == "dropout":
                    row[pins] = int(round(fault.size))
                elif fault.name == "saturate":
                    row[pins] = FULL_SCALE
                elif fault.name == "stuck":
                    row[pins] = self._stuck.setdefault(i, self._last.copy())[pins]
                elif fault.name == "drift-step":
                    row[pins] = row[pins] + int(round(fault.size))
                elif fault.name == "emi":
                    rng = self._rngs[i]
                    if t >= self._burst_until[i] and rng.random() < fault.rate * FRAME:
                        self._burst_until[i] = t + rng.uniform(0.01, 0.1)
                    if t < self._burst_until[i]:
                        row[pins] = row[pins] + int(round(rng.standard_normal() * fault.size))
            np.clip(row, 0, FULL_SCALE, out=row)
            self._last = clean
        return out


FRAME = 0.01
"""Seconds per readout frame (100 Hz)."""


@dataclass
class Jerk:
    """A sudden displacement of the limb (module docstring): `offset(t)` (3,) world metres.

    `onset` is the absolute scene time at which it starts (set when the traverse starts); the
    direction is fixed at the onset by `aim(limb_point, sensor_pose)`, so "toward" points from the
    limb's nearest point to the sensor then. The displacement follows a quintic smoothstep over
    `fault.duration` (peak speed 1.875 size / duration) and then holds.
    """

    fault: Fault
    onset: float = math.inf
    direction: np.ndarray | None = field(default=None)

    def aim(self, limb_point: np.ndarray, sensor_pose: np.ndarray) -> None:
        """Fix the direction from where the limb and the sensor are at the onset."""
        name = self.fault.direction
        if name in ("toward", "away"):
            d = sensor_pose[:3, 3] - np.asarray(limb_point, dtype=float)
            d = d if np.linalg.norm(d) > 1e-9 else -sensor_pose[:3, 2]
            d = d / np.linalg.norm(d) * (1.0 if name == "toward" else -1.0)
        elif name in ("up", "down"):
            d = np.array([0.0, 0.0, 1.0 if name == "up" else -1.0])
        else:
            d = sensor_pose[:3, 1] * [1.0, 1.0, 0.0]
            d = d / max(np.linalg.norm(d), 1e-9)
        self.direction = d

    def fraction(self, t: float) -> float:
        """How much of the displacement has happened at scene time t (0-1)."""
        s = (t - self.onset) / self.fault.duration
        if s <= 0.0:
            return 0.0
        if s >= 1.0:
            return 1.0
        return s**3 * (10.0 + s * (-15.0 + 6.0 * s))

    def offset(self, t: float) -> np.ndarray:
        """World displacement (3,) of the limb at scene time t."""
        if self.direction is None:
            return np.zeros(3)
        return self.fraction(t) * self.fault.size * self.direction
