"""Soft limbs: the skin and soft tissue under the washcloth as a Winkler layer, through MuJoCo's contact softness.

A limb capsule of radius R is bone and muscle under a soft layer. Pressed by the cloth over an
area A, the layer of modulus E and thickness h gives like a bed of springs (Winkler's
foundation, valid while the contact is wider than the layer is thick, or the layer is thin on
a stiffer core): stiffness K = E A / h. MuJoCo makes one contact per cloth triangle, so each
cloth-skin contact is such a spring over the triangle's area.

MuJoCo makes every contact a spring whose static stiffness scales with the effective mass m
behind it (for a triangle's contact, three vertices' worth at its centroid and one at a corner:
the stiffness is exact at the centroid and up to 3 times softer towards a corner): with solref (timeconst tc, damping ratio 1) and a constant impedance d
(solimp d, d, ...), K = c m / ((1 - d) tc^2), where c = 2 / (mu^2 (1 + mu^2)) for the
pyramidal friction cone with condim 3 (the normal force is shared by the pyramid's edges) and
1 for frictionless or elliptic contacts (measured in tests/test_tissue.py to 1e-9 against
static loads). `solref_for` inverts it for a wanted K. A time constant under MINIMUM_STEPS
physics steps is unstable; `solref_for` refuses it.

The limb's capsules take the cloth's contacts (`soften`): MuJoCo priority 2 over the cloth's
flex (priority 0), so a cloth-skin contact uses the limb's solref, solimp, friction and
adhesion. The tool's rigid parts (priority 0 on both sides mixes the solrefs) meet the limb
with a mass far above a cloth vertex's and stay nearly rigid against it: the soft layer is
modelled where the cloth presses, not for the plate's edge.

Parameters and sources:
- MODULUS = 26 kPa: gluteal subcutaneous tissue at about 1 N of indentation (Isogai 2022), the
  force range of a wipe; lower-limb soft tissue's effective modulus spans 0.22-58.4 kPa across
  sites and people (Zheng & Mak 1999, indentation of the lower limb: the initial modulus, which
  rises severalfold with strain). The sweep covers that range.
- THICKNESS_FRACTION = 0.48 of the capsule's radius: the anterior thigh's fat 10.4 +- 4.1 mm over
  28 +- 7 mm of muscle (38 mm) on a thigh of about 8 cm radius; the same fraction for the
  shank and the arm (the shank is stiffer than the thigh, which MODULUS's range covers).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["IMPEDANCE", "MINIMUM_STEPS", "MODULUS", "THICKNESS_FRACTION", "cone_factor", "soften", "solref_for",
           "winkler_stiffness"]

MODULUS = 26e3
"""Effective modulus (Pa) of the limbs' soft tissue."""
THICKNESS_FRACTION = 0.48
"""Thickness of the soft layer over a capsule's radius."""
IMPEDANCE = 0.95
"""MuJoCo's constant constraint impedance d for the soft contacts (solimp d, d): the law stays linear."""
MINIMUM_STEPS = 2.0
"""The shortest stable contact time constant, in physics steps."""
LIMB_PRIORITY = 2
"""MuJoCo contact priority of the limb over the cloth (its parameters decide their contacts)."""


def winkler_stiffness(modulus: float, thickness: float, area: float) -> float:
    """Stiffness (N/m) of a Winkler layer of modulus (Pa) and thickness (m) pressed over an area (m^2)."""
    return modulus * area / thickness


def cone_factor(friction: float, condim: int = 3, cone: int = mujoco.mjtCone.mjCONE_PYRAMIDAL) -> float:
    """How much stiffer MuJoCo's pyramidal cone makes a contact's normal direction than its solref says."""
    if condim == 1 or cone != mujoco.mjtCone.mjCONE_PYRAMIDAL:
        return 1.0
    return 2.0 / (friction**2 * (1.0 + friction**2))


def solref_for(stiffness: float, mass: float, *, cone_factor: float = 1.0, impedance: float = IMPEDANCE,
               timestep: float | None = None) -> tuple[float, float]:
    """The solref time constant (s) and impedance d that give a constraint of effective mass `mass`
    (kg) the static stiffness `stiffness` (N/m) (module docstring). With `timestep`, a time
    constant under MINIMUM_STEPS steps raises ValueError."""
    if not (stiffness > 0 and mass > 0 and 0 < impedance < 1):
        raise ValueError(f"bad soft constraint: stiffness {stiffness!r} N/m, mass {mass!r} kg, impedance {impedance!r}")
    timeconst = math.sqrt(cone_factor * mass / ((1.0 - impedance) * stiffness))
    if timestep is not None and timeconst < MINIMUM_STEPS * timestep:
        raise ValueError(f"a {stiffness:.0f} N/m contact on {mass * 1e3:.2f} g needs a time constant of "
                         f"{timeconst * 1e3:.2f} ms, under {MINIMUM_STEPS:g} physics steps of {timestep * 1e3:g} ms")
    return timeconst, impedance


def soften(model: mujoco.MjModel, limb_geoms: np.ndarray, *, contact_mass: float, contact_area: float, friction: float,
           adhesion: float, modulus: float = MODULUS) -> None:
    """Make the limb capsules soft for the cloth's contacts (module docstring): each capsule's solref
    and solimp give a cloth contact (effective mass kg, cloth area m^2) the Winkler stiffness of the
    capsule's soft layer; friction and adhesion (N per contact) are the wet cloth's."""
    if not (np.isfinite(modulus) and modulus > 0):
        raise ValueError(f"tissue modulus must be a positive number of pascals, got {modulus!r}")
    factor = cone_factor(friction, 3, model.opt.cone)
    for geom in limb_geoms:
        thickness = THICKNESS_FRACTION * float(model.geom_size[geom, 0])
        stiffness = winkler_stiffness(modulus, thickness, contact_area)
        timeconst, impedance = solref_for(stiffness, contact_mass, cone_factor=factor, timestep=model.opt.timestep)
        model.geom_solref[geom] = (timeconst, 1.0)
        model.geom_solimp[geom] = (impedance, impedance, 0.001, 0.5, 2.0)
        model.geom_priority[geom] = LIMB_PRIORITY
        model.geom_friction[geom, 0] = friction
        model.geom_adhesion[geom] = adhesion
