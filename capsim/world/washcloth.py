"""The wet washcloth under the sensor plate: a folded terry washcloth simulated as a MuJoCo flex.

The paper wipes with "a soft wet washcloth attached to the bottom" of the tool, and "the force
it applies is distributed across a large soft washcloth". Here that cloth is a 2D flex (a
GRID x GRID shell of vertices, `cloth_spec`, added to a scene by `attach`) hung under the plate:
the vertices within the plate's 115 x 85 mm footprint are attached to it (one MuJoCo connect equality each, to the
carrier body `washcloth` at the sensor site), the rest overhang the plate on every side and
drape over the limb under their weight, their bending stiffness and the wet cloth's adhesion
to the skin. Where the cloth touches the skin, and how hard, comes from the flex's contacts.

Parameters and where they come from (chosen from these sources before any trial was run;
experiments/sweeps sweep the thickness, the pile's modulus and the tissue's; every trial reports every
wipe threshold):

- Size and fold: a washcloth is about 33 x 33 cm (13 x 13 in; textileschool.com "Terry
  towels", size table). Folded in half twice, the usual way to hold one flat in the hand and the
  smallest fold that still covers the 11.5 x 8.5 cm plate with a margin for the overhang, it is
  FOLDED_SIDE = 16.5 cm square and LAYERS = 4 thick: it overhangs the plate by 2.5 cm along
  the limb and 4 cm to each side.
- THICKNESS = 12 mm: four wet terry layers of about 3 mm (an estimate: consumer guides give
  terry loop pile of 3.5-7 mm, eng.kakprosto.ru "how to choose towels", and wet loops lie down
  and cling; no measured wet thickness was found). The flex's collision radius is half of it, so
  the cloth's skin side is THICKNESS below the electrode face.
- Through-thickness compression, COMPRESSIVE_MODULUS = 2.5 kPa (secant): cotton fabric
  compresses about 25 % at 626 Pa (Sen'i Gakkaishi 54(3):152, pressure dependence of water
  absorption and compression of cotton fabrics): 626 Pa / 0.25. It is the compliance of each
  attachment (the pile between the plate and the cloth's skin side): a Winkler spring of
  stiffness E A / t per attached vertex, A the plate's footprint over the attached vertices,
  through the connect's solref (`capsim.world.tissue.solref_for`, linear with a constant
  impedance; tests/test_washcloth.py checks the static deflection against E A / t). The pile
  shears about as easily as it compresses, so the attachment is equally soft sideways (the
  connect is isotropic). Above about 1 kPa real cloth stiffens; the model stays linear.
- MASS = 0.163 kg: 4 layers x 16.5 x 16.5 cm of cloth at 1.5 kg/m^2 wet (a 500 g/m^2 terry
  holding about twice its weight of water once wrung out), spread over the vertices.
- Stretch and bending (the flex's shell: Young's modulus and thickness): a woven terry ground
  has a tensile stiffness of about 1 kN/m per layer, and a cotton terry towel a bending
  rigidity of about 1.3e-5 N m per layer (0.13 gf cm^2/cm, within the 0.1-0.5 gf cm^2/cm that
  KES-FB2 gives for cotton towels; an estimate with that range). The four layers of a fold
  slide on each other, so they add: TENSILE_STIFFNESS = 4 kN/m, BENDING_RIGIDITY = 5.2e-5 N m.
  A shell of thickness t and modulus E has E t = TENSILE_STIFFNESS and
  E t^3 / (12 (1 - nu^2)) = BENDING_RIGIDITY; POISSON = 0.3 (woven fabric, an estimate).
- Wet adhesion: a water film between a wet cloth and skin holds them together with the energy
  of two water surfaces, ADHESION_ENERGY = 2 gamma = 0.144 J/m^2 (gamma = 72 mN/m). The
  bending energy per area of the four-layer cloth wrapped on a limb of radius R is
  B / (2 R^2) = 0.009 J/m^2 at R = 5.5 cm, 16 times less: the wet cloth clings instead of
  tenting. In MuJoCo it is the limb's contact adhesion (`capsim.world.tissue.soften`): each
  cloth-skin contact pulls with the film's capillary pressure ADHESION_ENERGY / FILM = 96 Pa
  over its element's area (0.02 N), FILM = 1.5 mm the water held in the pile against the skin
  (half the terry's 3 mm). MuJoCo's adhesion acts only where the contact is (a margin would
  move the contact's rest distance out with it), so the film holds what touches, and the
  overhang reaches the skin by its weight and the wrap of the cloth.
- FRICTION = 0.7: textiles on moist skin, 0.5-0.8 (Gerhardt et al. 2008, J R Soc Interface
  5:1317, friction of skin against textiles rising with skin hydration); wet skin is at the high
  end. The limb's contact parameters (priority, `capsim.world.tissue`) decide the cloth-skin
  contacts, so the limb carries this friction for them.
- Numerics: the flex needs MuJoCo's discrete integrator (implicitfast is refused for flex
  elasticity, Euler diverges); it is stable at 2 ms steps. GRID = 9 (2.06 cm between
  vertices) costs 1.1-1.2 ms per physics step on one core, about 90 times the same scene without
  the cloth: about 55 ms of physics per control period, a bathing trial at about real time. No self-collision (the folded layers are one shell).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from capsim.world import tissue

__all__ = [
    "ADHESION", "ADHESION_ENERGY", "BENDING_RIGIDITY", "BODY", "COMPRESSIVE_MODULUS", "ELEMENT_AREA", "FILM", "FOLDED_SIDE",
    "FRICTION", "GRID", "LAYERS", "MASS", "MAX_THICKNESS", "PLATE", "POISSON", "PREFIX", "SPACING", "TENSILE_STIFFNESS", "THICKNESS",
    "Washcloth", "attach", "attached_grid", "cloth_spec", "shell",
]

BODY = "washcloth"
"""The carrier body of assets/sensor_tool.xml (at the sensor site) that the cloth is attached to."""
PREFIX = "washcloth_"
"""Name prefix of the cloth's vertex bodies in a scene."""
PLATE = (0.115, 0.085)
"""The plate's footprint (m) along the sensor x and y axes: where the cloth is attached."""
FOLDED_SIDE = 0.165
"""Side (m) of the folded square: a 33 cm washcloth folded in half twice."""
LAYERS = 4
"""Cloth layers in the fold."""
GRID = 9
"""Vertices along each side of the folded cloth."""
SPACING = FOLDED_SIDE / (GRID - 1)
"""Distance (m) between neighbouring vertices."""
ELEMENT_AREA = 0.5 * SPACING**2
"""Area (m^2) of one of the flex's triangles: what one cloth-skin contact stands for (MuJoCo makes
one contact per triangle and limb capsule)."""
THICKNESS = 0.012
"""Uncompressed thickness (m) of the folded wet cloth."""
MAX_THICKNESS = 0.03
"""Thickest cloth (m) `Washcloth.configure` takes: a bath towel folded to four layers."""
COMPRESSIVE_MODULUS = 2.5e3
"""Secant through-thickness modulus (Pa) of the cloth: 626 Pa at 25 % strain."""
MASS = LAYERS * FOLDED_SIDE**2 * 1.5
"""Mass (kg) of the wet folded cloth: 1.5 kg/m^2 per wet layer."""
TENSILE_STIFFNESS = LAYERS * 1.0e3
"""In-plane tensile stiffness (N/m) of the fold: 1 kN/m per layer."""
BENDING_RIGIDITY = LAYERS * 1.3e-5
"""Bending rigidity (N m) of the fold: 1.3e-5 N m per layer."""
POISSON = 0.3
"""Poisson's ratio of the cloth's shell."""
ADHESION_ENERGY = 0.144
"""Adhesion energy (J/m^2) of a water film between the wet cloth and skin: twice water's surface tension."""
FILM = 0.0015
"""Thickness (m) of the water film whose capillary pressure holds the wet cloth to the skin."""
ADHESION = ADHESION_ENERGY / FILM * ELEMENT_AREA
"""Adhesion (N) of one cloth-skin contact."""
FRICTION = 0.7
"""Sliding friction of wet terry on skin."""
DAMPING = 1e-3
"""The shell's Rayleigh damping (s): numerical, a few physics steps, so that the cloth settles."""


def shell(tensile: float = TENSILE_STIFFNESS, bending: float = BENDING_RIGIDITY, poisson: float = POISSON
          ) -> tuple[float, float]:
    """Young's modulus (Pa) and thickness (m) of the elastic shell that has the tensile stiffness E t
    (N/m) and the bending rigidity E t^3 / (12 (1 - nu^2)) (N m) of the cloth."""
    thickness = math.sqrt(12.0 * bending * (1.0 - poisson**2) / tensile)
    return tensile / thickness, thickness


def cloth_spec(thickness: float = THICKNESS) -> mujoco.MjSpec:
    """The cloth as a spec of its own (a flexcomp in its worldbody, vertices along the world axes
    about the origin) for `mujoco.MjSpec.attach`; its vertices are placed under the plate by
    `Washcloth.lay_on`."""
    young, shell_thickness = shell()
    return mujoco.MjSpec.from_string(f"""<mujoco><worldbody>
  <flexcomp name="{PREFIX.rstrip('_')}" type="grid" dim="2" count="{GRID} {GRID} 1" spacing="{SPACING} {SPACING} {SPACING}"
            radius="{0.5 * thickness}" mass="{MASS}" rgba="0.95 0.95 1 1">
    <contact condim="3" selfcollide="none" contype="1" conaffinity="2" priority="0" friction="{FRICTION} 0.005 0.0001"/>
    <elasticity young="{young}" poisson="{POISSON}" thickness="{shell_thickness}" damping="{DAMPING}" elastic2d="both"/>
    <edge equality="false"/>
  </flexcomp>
</worldbody></mujoco>""")


def attached_grid() -> np.ndarray:
    """Whether each vertex (GRID^2, row-major as the flex: x outer, y inner) lies within the plate's
    footprint, where the cloth is attached to it."""
    x, y = _grid().T
    return (np.abs(x) <= 0.5 * PLATE[0] + 1e-9) & (np.abs(y) <= 0.5 * PLATE[1] + 1e-9)


def _grid() -> np.ndarray:
    """The vertices' (x, y) in the sensor frame (GRID^2, 2), row-major as the flex."""
    ticks = (np.arange(GRID) - 0.5 * (GRID - 1)) * SPACING
    return np.array([(x, y) for x in ticks for y in ticks])


def attach(spec: mujoco.MjSpec) -> None:
    """Add the cloth to a scene's spec: the flex at the world's origin, and a connect from each
    attached vertex to the carrier body (its anchor there is set by `Washcloth.lay_on`)."""
    spec.attach(cloth_spec(), frame=spec.worldbody.add_frame(), prefix=PREFIX)
    for index in np.flatnonzero(attached_grid()):
        equality = spec.add_equality()
        equality.type = mujoco.mjtEq.mjEQ_CONNECT
        equality.objtype = mujoco.mjtObj.mjOBJ_BODY
        equality.name = f"{PREFIX}attach_{index}"
        equality.name1 = f"{PREFIX}{PREFIX.rstrip('_')}_{index}"
        equality.name2 = BODY


class Washcloth:
    """Named accessors for the cloth of a compiled scene model (module docstring).

    Attributes: bodies (vertex body ids, flex order), attached (bool per vertex), equalities (the
    connect ids, in the order of the attached vertices), flex (the flex id), grid ((x, y) of each
    vertex in the sensor frame, m), limb_geoms (ids of the geoms the cloth wipes: the limb).
    """

    def __init__(self, model: mujoco.MjModel, limb_geoms: tuple[str, ...] = ("limb_0", "limb_1", "limb_2")):
        self.model = model
        self.flex = 0
        if model.nflex != 1:
            raise ValueError(f"the model has {model.nflex} flexes; a washcloth scene has one")
        self.carrier = model.body(BODY).id
        start, count = model.flex_vertadr[0], model.flex_vertnum[0]
        self.bodies = model.flex_vertbodyid[start:start + count].copy()
        self.grid = _grid()
        self.attached = attached_grid()
        self.equalities = np.array([model.equality(f"{PREFIX}attach_{i}").id for i in np.flatnonzero(self.attached)])
        joints = np.array([model.body_jntadr[b] for b in self.bodies])
        self.qpos_index = model.jnt_qposadr[joints][:, None] + np.arange(3)
        self.dof_index = model.jnt_dofadr[joints][:, None] + np.arange(3)
        self.limb_geoms = np.array([model.geom(n).id for n in limb_geoms if mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0], dtype=int)
        self.attached_area = PLATE[0] * PLATE[1] / int(self.attached.sum())
        """Plate area (m^2) each attached vertex carries."""

    @property
    def thickness(self) -> float:
        """Uncompressed thickness (m) of the cloth in this model."""
        return 2.0 * float(self.model.flex_radius[self.flex])

    @property
    def vertex_mass(self) -> float:
        """Mass (kg) of one vertex."""
        return float(self.model.body_mass[self.bodies[0]])

    @property
    def contact_mass(self) -> float:
        """Effective mass (kg) of a cloth-skin contact at a triangle's centroid: its three vertices
        move together (1 / sum of w_i^2 / m at weights w_i = 1/3). At a vertex it is a third of it."""
        return 3.0 * self.vertex_mass

    def positions(self, data: mujoco.MjData) -> np.ndarray:
        """World positions (GRID^2, 3) of the vertices (the cloth's mid-surface)."""
        return data.xpos[self.bodies].copy()

    def rest_layout(self) -> np.ndarray:
        """The vertices laid flat in the sensor frame (GRID^2, 3): their mid-surface half a thickness
        below the electrode face."""
        return np.column_stack([self.grid, np.full(len(self.grid), -0.5 * self.thickness)])

    def rest_positions(self, data: mujoco.MjData) -> np.ndarray:
        """World positions (GRID^2, 3) of the vertices laid flat under the plate where it is now (`rest_layout`)."""
        origin = data.xpos[self.carrier]
        rotation = data.xmat[self.carrier].reshape(3, 3)
        return origin + self.rest_layout() @ rotation.T

    def lay_on(self, data: mujoco.MjData) -> None:
        """Lay the cloth flat under the plate where it is now (vertices at rest), with each
        attached vertex's anchor on the carrier where the vertex is."""
        model = self.model
        mujoco.mj_kinematics(model, data)
        target = self.rest_positions(data)
        data.qpos[self.qpos_index] = target - model.body_pos[self.bodies]
        data.qvel[self.dof_index] = 0.0
        model.eq_data[self.equalities, 0:3] = 0.0
        model.eq_data[self.equalities, 3:6] = self.rest_layout()[self.attached]
        mujoco.mj_forward(model, data)

    def configure(self, *, modulus: float | None = None, thickness: float | None = None) -> None:
        """Set the cloth's through-thickness modulus (Pa) and uncompressed thickness (m) in the
        compiled model: the flex's radius, and the attachments' solref for E A / t."""
        model = self.model
        modulus = COMPRESSIVE_MODULUS if modulus is None else modulus
        thickness = self.thickness if thickness is None else thickness
        if not (np.isfinite(thickness) and 0.0 < thickness <= MAX_THICKNESS):
            raise ValueError(f"cloth thickness must be in (0, {MAX_THICKNESS}] m, got {thickness!r}")
        if not (np.isfinite(modulus) and modulus > 0.0):
            raise ValueError(f"cloth modulus must be a positive number of pascals, got {modulus!r}")
        if 0.5 * thickness >= 0.5 * SPACING:
            raise ValueError(f"cloth thickness {thickness} m is too thick for the vertex spacing {SPACING:.4f} m")
        model.flex_radius[self.flex] = 0.5 * thickness
        stiffness = modulus * self.attached_area / thickness
        timeconst, impedance = tissue.solref_for(stiffness, self.vertex_mass, cone_factor=1.0)
        model.eq_solref[self.equalities] = (timeconst, 1.0)
        model.eq_solimp[self.equalities] = (impedance, impedance, 0.001, 0.5, 2.0)

    def compressions(self, data: mujoco.MjData) -> np.ndarray:
        """Compression (m) of each attached vertex's pile: how far it sits above its rest place,
        along the sensor normal."""
        rotation = data.xmat[self.carrier].reshape(3, 3)
        offset = (self.positions(data) - self.rest_positions(data))[self.attached]
        return offset @ rotation[:, 2]

    def contacts(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cloth's contacts with the limb now: the flex triangle (K,), the world contact point
        (K, 3) and the normal force (K,, N; the film's adhesion pulls, so it can be negative)."""
        model = self.model
        limb = set(self.limb_geoms.tolist())
        elements, points, forces = [], [], []
        wrench = np.zeros(6)
        for c in range(data.ncon):
            contact = data.contact[c]
            if contact.flex[0] != self.flex and contact.flex[1] != self.flex:
                continue
            if int(contact.geom[0]) not in limb and int(contact.geom[1]) not in limb:
                continue
            side = 0 if contact.flex[0] == self.flex else 1
            mujoco.mj_contactForce(model, data, c, wrench)
            elements.append(int(contact.elem[side]))
            points.append(contact.pos.copy())
            forces.append(wrench[0])
        if not elements:
            return np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0)
        return np.array(elements), np.array(points), np.array(forces)

    @property
    def triangles(self) -> np.ndarray:
        """The flex's triangles (M, 3) as vertex indices."""
        model = self.model
        start, count = model.flex_elemdataadr[self.flex], model.flex_elemnum[self.flex]
        return model.flex_elem[start:start + 3 * count].reshape(count, 3) - model.flex_vertadr[self.flex]
