"""The estimator choice: what Algorithm 2's policy closes its loop on, by name.

A `PoseEstimator` maps a reading window (50, 6) in counts to y_hat = (p_y, p_z, theta_y,
theta_z); its `normalisation` is the training normalisation of a trained network (the sensor-fault
monitor calibrates on it) and None for the others. The five (`ESTIMATORS`):

| name         | class       | what it reports                                                         |
|--------------|-------------|-------------------------------------------------------------------------|
| model        | Model       | the trained network (`capsim.learning.network.Estimator`)               |
| baseline     | HeightOnly  | the single-electrode height model of the same checkpoint; p_y = theta = 0 |
| ground-truth | GroundTruth | the scene's label: an upper bound on what sensing can do                |
| open-loop    | OpenLoop    | y_desired: no sensing, the tool moves in a straight line                |
| likelihood   | Likelihood  | the MAP pose under the fast path and the readout model (`likelihood`)   |

`make_estimator` builds one by name. A checkpoint is loaded once per process and file version
(`load_checkpoint`), however many trials use it. A new estimator is a class with `name`,
`normalisation` and `__call__`, its name in ESTIMATORS and a branch in `make_estimator`; evaluate's
--estimator (and a sweep's `estimator` axis) then takes it.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Protocol

import numpy as np

from capsim.constants import N_CHANNELS, WINDOW
from capsim.errors import ConfigurationError
from capsim.learning.likelihood import Likelihood
from capsim.learning.network import (
    Estimator,
    HeightBaseline,
    Normalisation,
    load_estimator,
)
from capsim.sensing.readout import ReadoutConfig
from capsim.sensing.sensor import Sensor

__all__ = ["BASELINES", "ESTIMATORS", "TRAINED", "GroundTruth", "HeightOnly", "Model", "OpenLoop", "PoseEstimator",
           "load_checkpoint", "make_estimator"]

ESTIMATORS = ("model", "baseline", "ground-truth", "open-loop", "likelihood")
"""The estimators by name (module docstring)."""
BASELINES = ("baseline", "open-loop")
"""The estimators a study runs beside the main one for comparison."""
TRAINED = ("model", "baseline")
"""The estimators read from a checkpoint."""


class PoseEstimator(Protocol):
    """Maps a reading window (50, 6) in counts to y_hat (4,); `truth` is the scene's label now,
    which only the ground-truth estimator looks at."""

    name: str
    normalisation: Normalisation | None
    """The trained network's input normalisation; None for an estimator that was not trained."""

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray: ...


class Model:
    """The trained network (`capsim.learning.network.Estimator`)."""

    name = "model"

    def __init__(self, network: Estimator):
        self.network = network
        self.normalisation = network.normalisation

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray:
        return self.network.predict(window)


class HeightOnly:
    """The single-electrode baseline: p_y = theta = 0, p_z from `HeightBaseline`."""

    name = "baseline"
    normalisation = None

    def __init__(self, baseline: HeightBaseline):
        self.baseline = baseline

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray:
        return np.array([0.0, float(self.baseline.predict(window)), 0.0, 0.0])


class GroundTruth:
    """The scene's own label: an upper bound on what sensing can do."""

    name = "ground-truth"
    normalisation = None

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray:
        return np.array(truth, dtype=float)


class OpenLoop:
    """No sensing: it reports y_desired, so the PD law commands nothing and the tool moves in a
    straight line along its starting x axis."""

    name = "open-loop"
    normalisation = None

    def __init__(self, desired: np.ndarray):
        self.desired = np.array(desired, dtype=float)

    def __call__(self, window: np.ndarray, truth: np.ndarray) -> np.ndarray:
        return self.desired.copy()


def load_checkpoint(path: Path, cover: str) -> Estimator:
    """The checkpoint at `path`, checked for the trial's window, electrodes and sensor cover; loaded
    once per process for each version of the file (its path, size and modification time).
    ConfigurationError (one line) if it is missing or unusable."""
    path = Path(path)
    try:
        stat = path.stat()
    except OSError:
        stat = None
    try:
        return _load(path, path.resolve(), None if stat is None else (stat.st_size, stat.st_mtime_ns), cover)
    except (FileNotFoundError, ValueError) as error:
        raise ConfigurationError(str(error).splitlines()[0]) from None


@lru_cache(maxsize=8)
def _load(path: Path, resolved: Path, version: tuple[int, int] | None, cover: str) -> Estimator:
    """`load_estimator`, cached on the file's `resolved` path and `version` (`path` as given names it in errors)."""
    return load_estimator(path, expect_window=WINDOW, expect_channels=N_CHANNELS, expect_sensor={"cover": cover})


def make_estimator(name: str, *, model: Path, cover: str, desired: np.ndarray, sensor: Sensor | None = None,
                   readout: ReadoutConfig | None = None) -> PoseEstimator:
    """The estimator `name` (one of ESTIMATORS): model and baseline read the checkpoint `model` for
    the sensor `cover` (`load_checkpoint`), open-loop reports `desired`, likelihood models `sensor`
    (default `Sensor(cover=cover)`) read through `readout` (default `ReadoutConfig()`)."""
    if name == "ground-truth":
        return GroundTruth()
    if name == "likelihood":
        return Likelihood(Sensor(cover=cover) if sensor is None else sensor, readout)
    if name == "open-loop":
        return OpenLoop(desired)
    if name not in TRAINED:
        raise ConfigurationError(f"unknown estimator {name!r}; expected one of {', '.join(ESTIMATORS)}")
    checkpoint = load_checkpoint(model, cover)
    return Model(checkpoint) if name == "model" else HeightOnly(checkpoint.baseline)
