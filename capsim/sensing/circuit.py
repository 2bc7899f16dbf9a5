"""The touch-sense measurement circuit: the conductor network around the electrodes, its
reduction at the touch-sense frequency, and what each electrode reports (`measure`).

The circuit's parameters come from a sensor (`capsim.sensing.sensor.Sensor`: `frequency`,
`stray_capacitance`, `body_ground_capacitance`), passed in; this module knows no layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from capsim.constants import N_ELECTRODES

__all__ = ["MODES", "Mode", "Network", "circuit_loading", "loaded_readings", "measure"]

Mode = Literal["grounded", "floating"]
MODES = ("grounded", "floating")


@dataclass
class Network:
    """Conductor nodes of one pose and the circuit around them.

    Nodes: 6 electrodes, then the wet cloth's panels (if any), then the limb (if present).
    """

    sensor: "capsim.sensing.sensor.Sensor"
    maxwell: np.ndarray
    cloth_links: np.ndarray
    cloth_contact: np.ndarray
    has_limb: bool

    def readings(self, mode: Mode) -> np.ndarray:
        """Capacitance each electrode reports (6,), farads, in the given measurement mode."""
        return measure(self.sensor, self.reduced(), self.has_limb, mode)

    def reduced(self) -> np.ndarray:
        """The network seen from the electrodes (and the limb): Y / (j omega), complex (K, K).

        Y is the nodal admittance at the touch-sense frequency: j omega times the Maxwell
        matrix plus the cloth's sheet and contact conductances. No current enters a cloth
        node from outside, so eliminating the cloth nodes (Kron reduction) is exact, and the
        pin strays and the body's earth coupling, which attach to the nodes kept, stay free.
        Without a cloth this is the Maxwell matrix itself.
        """
        n = len(self.maxwell)
        if n == N_ELECTRODES + self.has_limb:
            return self.maxwell
        omega = 2 * np.pi * self.sensor.frequency
        y = 1j * omega * self.maxwell.astype(complex)
        links = [(int(a) + N_ELECTRODES, int(b) + N_ELECTRODES, g) for a, b, g in self.cloth_links]
        links += [
            (N_ELECTRODES + k, n - 1, g) for k, g in enumerate(self.cloth_contact) if g > 0 and self.has_limb
        ]
        for a, b, g in links:
            y[[a, b], [a, b]] += g
            y[a, b] -= g
            y[b, a] -= g
        kept = np.r_[np.arange(N_ELECTRODES), [n - 1] if self.has_limb else []].astype(int)
        cloth = np.setdiff1d(np.arange(n), kept)
        y = y[np.ix_(kept, kept)] - y[np.ix_(kept, cloth)] @ np.linalg.solve(y[np.ix_(cloth, cloth)], y[np.ix_(cloth, kept)])
        return y / (1j * omega)


def measure(sensor: "capsim.sensing.sensor.Sensor", network: np.ndarray, has_limb: bool, mode: Mode) -> np.ndarray:
    """What each electrode reports (..., 6), farads, for conductor networks (..., K, K).

    `network` is a Maxwell matrix or, with a wet cloth, the complex Y / (j omega) of
    `Network.reduced`; nodes: electrodes 0-5, then the limb (if `has_limb`). touchRead
    drives one electrode at a time; the others are grounded ("grounded") or float on their
    pin strays ("floating"); the limb floats on the body's earth coupling (or is earthed when
    that is None). The reading is the in-phase charge per volt, Im(I) / omega, at the
    touch-sense frequency; in floating mode it includes the driven pin's own stray capacitance.
    """
    loading, free = circuit_loading(sensor, network.shape[-1], has_limb, mode)
    return loaded_readings((network + loading)[..., :free, :free], mode)


def loaded_readings(network: np.ndarray, mode: Mode) -> np.ndarray:
    """`measure` of networks (..., F, F) that carry the circuit's loading (`circuit_loading`),
    restricted to their free nodes."""
    # With Y = j omega N, every current below is j omega times the same expression in N, so
    # the reading Im(I) / omega is the real part of that expression: the solve stays in N,
    # real without a cloth.
    if mode == "floating":
        # Every pin carries its stray; with no current into the floating nodes, the driven
        # electrode's current is 1 / Z_ii of the impedance matrix Z = Y^-1 of all free nodes.
        return (1.0 / np.diagonal(np.linalg.inv(network), axis1=-2, axis2=-1)[..., :N_ELECTRODES]).real
    # Neighbours at 0 V: the electrodes' Schur complement over the free (limb) node.
    schur = network[..., :N_ELECTRODES, :N_ELECTRODES]
    if network.shape[-1] > N_ELECTRODES:
        rest = slice(N_ELECTRODES, None)
        schur = schur - network[..., :N_ELECTRODES, rest] @ np.linalg.solve(network[..., rest, rest],
                                                                             network[..., rest, :N_ELECTRODES])
    electrodes = np.arange(N_ELECTRODES)
    return schur[..., electrodes, electrodes].real


@lru_cache(maxsize=64)
def circuit_loading(sensor: "capsim.sensing.sensor.Sensor", k: int, has_limb: bool, mode: Mode) -> tuple[np.ndarray, int]:
    """What the circuit adds to a network's diagonal (K, K): the body's earth coupling on the
    limb, and in floating mode the pin strays on the electrodes; and how many of the nodes are
    free (an earthed limb is at 0 V)."""
    loading = np.zeros(k)
    if has_limb and sensor.body_ground_capacitance is not None:
        loading[k - 1] = sensor.body_ground_capacitance
    if mode == "floating":
        loading[:N_ELECTRODES] = sensor.stray_capacitance
    loading = np.diag(loading)
    loading.flags.writeable = False
    return loading, k - 1 if has_limb and sensor.body_ground_capacitance is None else k
