"""The paper's six-electrode capacitive sensor: layout, covers, measurement modes.

Sensor frame: origin at the centre of the electrode face, the sensing face looks along -z,
x is the 3-electrode axis (the tool's X axis), y the 2-electrode axis. Electrodes are 3 cm
copper squares at x in {-42.5, 0, +42.5} mm and y in {+27.5, -27.5} mm on a 115 x 85 mm
polycarbonate plate, numbered row-major: index = 3 * row + column, row 0 at y = +27.5 mm,
columns with x ascending.

The limb is a perfect conductor (tissue relaxes in 30-200 ns, far faster than the
microsecond touch-sense cycle) tied to earth through the body's coupling capacitance.
Readings come from a nodal solve of the conductors' Maxwell matrix at the touch-sense
frequency, with the other electrodes either grounded ("grounded": C_ii) or floating on
their pin + trace stray capacitance ("floating": what touchRead sees; it includes the
measured pin's own stray capacitance).

Covers (``cover=``):
- ``"none"``: bare electrodes.
- ``"gown"``: a dry hospital-gown fabric layer lying on the limb, thickness ``gown_thickness``
  (0.4 mm: woven cotton/polyester gowns are 0.3-0.5 mm) and relative permittivity
  ``gown_permittivity`` (1.6: fibre-air mixtures of such fabrics measure 1.4-2.0). A layer of
  thickness t and permittivity eps_r crossed by the field along its normal is equivalent to a
  vacuum gap t / eps_r, so the fabric brings the limb's surface t (1 - 1 / eps_r) = 0.15 mm
  closer (thin-layer approximation, t << gap and t << limb radius). The gown is therefore
  nearly transparent: it changes the reading by under 1 % beyond 1.5 cm, which is why the
  paper could sense through it.
- ``"wet_cloth"``: a wet washcloth of thickness ``cloth_thickness`` (10 mm, folded) wrapped
  under the plate. Its water (conductivity 0.005-0.05 S/m) makes it a resistive sheet of
  ``cloth_sheet_resistance`` (3e4 ohm/sq) at its mid-plane, modelled panel by panel as an
  RC network: every cloth panel is a conductor node of the Maxwell matrix, neighbouring
  panels are joined by the sheet's conductance, and panels whose skin lies within the cloth's
  lower half are tied to the limb by ``cloth_contact_conductance`` (S/m^2, wet skin contact);
  cloth inside the limb is compressed onto the skin and becomes part of it. Off the skin the
  cloth floats, couples neighbouring electrodes and raises the baseline; on the skin it takes
  the body's potential. Readings are therefore substantially different from dry ones. The
  cloth nodes are eliminated exactly at the touch-sense frequency (`Network.reduced`), which
  leaves a complex network over the electrodes and the limb.

Module map: the layout, the cloth's sheet and its contact rule live in `capsim.sensing.layout`, the
touch-sense circuit in `capsim.sensing.circuit`, the boundary-element solve in `capsim.sensing.reference`,
the surrogate in `capsim.sensing.fastpath.surrogate`; this module is the facade that ties them to one sensor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import trimesh

from capsim.constants import COVERS, N_ELECTRODES, Cover
from capsim.sensing import layout, reference
from capsim.sensing.circuit import MODES, Mode, Network
from capsim.sensing.fastpath import surrogate as fastpath
from capsim.sensing.layout import Resolution

__all__ = ["Method", "Sensor"]

Method = Literal["fast", "reference"]



@dataclass(frozen=True)
class Sensor:
    """The six-electrode sensor with its cover, pin strays and the body's earth coupling."""

    cover: Cover = "none"
    stray_capacitance: tuple[float, ...] = (7.9e-12, 9.2e-12, 8.4e-12, 10.6e-12, 6.8e-12, 11.3e-12)
    """Pin + trace stray capacitance of each electrode, F (bare pins read 6-12 pF)."""
    body_ground_capacitance: float | None = 200e-12
    """Body-to-earth coupling, F (100-400 pF); None ties the limb to earth directly."""
    frequency: float = 0.5e6
    """Touch-sense excitation frequency, Hz."""
    gown_thickness: float = 0.4e-3
    gown_permittivity: float = 1.6
    cloth_thickness: float = 0.010
    cloth_sheet_resistance: float = 3.0e4
    """Ohm per square of the wet cloth."""
    cloth_contact_conductance: float = 2.0
    """S/m^2 through wet cloth onto skin (water 0.01 S/m across 5 mm)."""
    resolution: Resolution = field(default_factory=Resolution)

    def __post_init__(self) -> None:
        if self.cover not in COVERS:
            raise ValueError(f"unknown cover {self.cover!r}; expected one of {COVERS}")
        object.__setattr__(self, "stray_capacitance", tuple(float(c) for c in self.stray_capacitance))
        if len(self.stray_capacitance) != N_ELECTRODES or min(self.stray_capacitance) < 0:
            raise ValueError("stray_capacitance must be six non-negative values in farads")
        if self.body_ground_capacitance is not None and not self.body_ground_capacitance > 0:
            raise ValueError("body_ground_capacitance must be positive (farads) or None")

    def electrodes(self, divisions: int | None = None) -> list[trimesh.Trimesh]:
        """The six electrode sheets (sensor frame, metres), row-major."""
        return layout.electrode_sheets(divisions or self.resolution.electrode_divisions)

    def capacitance(
        self, capsules: np.ndarray, method: Method = "fast", mode: Mode = "floating"
    ) -> np.ndarray:
        """Per-electrode capacitance (..., 6), farads, with the limb given as capsules (..., M, 7).

        Capsules are [x0, y0, z0, x1, y1, z1, radius] in the sensor frame; M = 0 is free space.
        """
        capsules = layout.check_capsules(capsules)
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; expected 'grounded' or 'floating'")
        if method == "reference":
            flat = capsules.reshape(int(np.prod(capsules.shape[:-2])), *capsules.shape[-2:])
            out = np.array([self.reference_network(c).readings(mode) for c in flat])
            return out.reshape(*capsules.shape[:-2], N_ELECTRODES)
        if method == "fast":
            return fastpath.capacitance(self, capsules, mode)
        raise ValueError(f"unknown method {method!r}; expected 'fast' or 'reference'")

    def effective_capsules(self, capsules: np.ndarray) -> np.ndarray:
        """The limb as the field sees it: the gown's equivalent gap makes it look thicker."""
        if self.cover != "gown":
            return capsules
        grown = capsules.copy()
        grown[..., 6] += self.gown_thickness * (1.0 - 1.0 / self.gown_permittivity)
        return grown

    def reference_network(self, capsules: np.ndarray) -> Network:
        """Boundary-element solve of one pose: the conductor network of electrodes, cloth, limb."""
        return reference.reference_network(self, capsules)

    def cloth_sheet(self) -> tuple[np.ndarray, np.ndarray]:
        """This sensor's wet-cloth panels and sheet links (`capsim.sensing.layout.cloth_sheet`)."""
        return layout.cloth_sheet(self.cloth_thickness, self.cloth_sheet_resistance, self.resolution.cloth_divisions)

    def cloth_contact(self, skin_gap: np.ndarray, areas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which cloth panels stay off the skin, and each panel's conductance to it (siemens);
        the rule of `capsim.sensing.layout.cloth_contact` with this sensor's cloth."""
        return layout.cloth_contact(skin_gap, areas, self.cloth_thickness, self.cloth_contact_conductance)
