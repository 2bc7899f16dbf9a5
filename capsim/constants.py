"""Facts shared across capsim, defined once: the sensor's channels, the readout's rate, the
estimator's window and labels, the controller's period.

This module imports nothing from capsim; every other module may import it.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = ["COVERS", "CONTROL_PERIOD", "Cover", "LABEL_NAMES", "LABEL_UNITS", "N_CHANNELS", "N_ELECTRODES",
           "SAMPLE_RATE_HZ", "TARGET_HIGH", "TARGET_LOW", "WINDOW"]

Cover = Literal["none", "gown", "wet_cloth"]
COVERS = ("none", "gown", "wet_cloth")
"""What covers the sensor plate: nothing, the dry gown (dressing) or the wet washcloth (bathing).
The one vocabulary of the tool variant: the sensor model's cover (`capsim.sensing.sensor`), the
mechanical attachment on the tool (`capsim.world.scene`), the cover a dataset was collected with
and the cover a checkpoint was trained for."""
N_ELECTRODES = 6
"""Electrodes of the paper's sensor (row-major, `capsim.sensing.layout`)."""
N_CHANNELS = N_ELECTRODES
"""Readout channels: one per electrode."""
SAMPLE_RATE_HZ = 100.0
"""Readout rate of the Teensy (Hz)."""
WINDOW = 50
"""Samples per window (h): 0.5 s at 100 Hz."""
CONTROL_PERIOD = 0.1
"""Control period of Algorithms 1 and 2 (s): 10 Hz."""
LABEL_NAMES = ("p_y", "p_z", "theta_y", "theta_z")
"""The label y of a sensor pose relative to a limb (`capsim.geometry.label_pose`)."""
LABEL_UNITS = ("m", "m", "rad", "rad")
TARGET_LOW = np.array([-0.10, 0.0, -np.pi / 8, -np.pi / 8])
TARGET_HIGH = np.array([0.10, 0.15, np.pi / 8, np.pi / 8])
"""Corners of S, the training range of Algorithm 1: the labels (p_y, p_z, theta_y, theta_z) [m, m,
rad, rad] relative to a location's y = 0 that the collection draws its targets from; the policy
clamps its targets to it and the sensor-fault monitor flags estimates far outside it."""
TARGET_LOW.setflags(write=False)
TARGET_HIGH.setflags(write=False)
