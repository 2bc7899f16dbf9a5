"""Powder on a limb for the bathing trials, and the washcloth wiping it off.

The paper "placed a small amount of vibrant blue powder across the limb, which the robot wiped
off during a trial" and counts a trial a success when the robot "cleaned all visible blue powder
off" (leg: "wiping blue powder off of a participant's lower leg"; arm: the forearm and upper arm,
hand -> shoulder). Here the powder is a grid of particles on the limb's skin.

Visible powder (what success asks for):
- Where along the limb: the segments the paper shows wiped (`SEGMENTS`: the lower leg, from the
  knee to where the leg's traversal ends before the ankle; the forearm and upper arm, wrist ->
  shoulder), every SPACING (1 cm) along the axis.
- Across: the strip along the top of the limb that the paper's camera saw and that the cloth
  (8.5 cm wide) covers when centred: every SPACING of arc length within BAND_HALF_WIDTH (2 cm)
  either side of the top line (the line of the surface under the upward normal of the axis, as
  in `capsim.world.scene.surface_pose`). The paper's images look down on the limb; the powder on its
  flanks and underside is neither in the picture nor on the cloth's path. The 2 cm half-width is
  an assumption (the paper gives no width), not fitted to any result.
- Particles ride on their capsule (they follow a moving limb). Grid points inside a neighbouring
  capsule (the first few cm of the shin under the thigh's rounded knee end, of the forearm under
  the upper arm's at the elbow) lie under the skin and carry no powder.

The wipe rule (`Powder.update`, every control tick): a particle is wiped by a cloth element
(`capsim.world.washcloth`) when
- it lies in the element's footprint (seen along the sensor normal) and no deeper beneath the
  element's bottom face than the element drapes over the limb: the sagitta (w/2)^2 / (2 R) of
  its 21.25 mm width w across a limb of radius R (1-2 mm; the compressed cloth conforms that much
  within one element, which MuJoCo's rigid box does not), and
- that element presses the skin with a mean pressure (the force it transmits, spring + damper
  + stop, over its footprint: `Washcloth.pressures`) of at least MIN_PRESSURE, and
- the element slides over it: the particle's displacement in the cloth's plane, summed over the
  ticks in which both hold, reaches WIPE_DISTANCE.

MIN_PRESSURE = 5 mmHg (667 Pa): Konya et al. (2022, "Combination of minimum wiping pressure and
number of wipings that can remove pseudo-skin dirt", and BMC Nursing 22:18, 2023) wiped
pseudo-dirt off 50 adults' forearms at six pressure levels and measured the removal by colour
image analysis: aqueous (non-oily) dirt was removed almost completely by a single wipe at
>= 5 mmHg, their lowest level; nurses wipe with 10-25 mmHg (1.3-3.3 kPa). A dry powder taken up
by a wet cloth is the aqueous case; below 5 mmHg there is no measurement, so the rule does not
credit it.
WIPE_DISTANCE = 2 cm: one wipe in those studies drags the pressed part of the towel across the
dirt; a hand presses a folded towel over a finger-width patch (~2 cm), so 2 cm of pressed
sliding stands for one wipe. (A grain is swept by a few terry loops within a few mm, so this is
conservative.)

`Powder.fraction_removed` (wiped particles / visible particles, 0-1) is the continuous metric;
`Powder.history` keeps each tick's per-particle pressure and slide so that the outcome under any
other threshold can be recomputed without rerunning (`fraction_removed_at`).
"""

from __future__ import annotations

import numpy as np

from capsim.sensing.meshing import closest_on_segments
from capsim.world import scene as scenes
from capsim.world import traversal, washcloth

__all__ = ["BAND_HALF_WIDTH", "BURIED_DEPTH", "CENTRE_HALF_WIDTH", "MIN_PRESSURE", "SEGMENTS", "SPACING", "THRESHOLDS", "WIPE_DISTANCE",
           "Powder"]

SEGMENTS: dict[str, tuple[tuple[int, float, float], ...]] = {
    "leg": ((1, 0.0, traversal.TRAVERSALS["leg"][-1][2]),),
    "arm": ((1, 1.0, 0.0), (0, 1.0, 0.0)),
}
"""Powdered pieces of the limb: (capsule index, start fraction, end fraction), as scene.TRAVERSALS."""

SPACING = 0.01
"""Particle spacing (m) along the axis and across the band."""
BAND_HALF_WIDTH = 0.02
"""Half-width (m, arc length) of the visible band either side of the top line."""
MIN_PRESSURE = 5.0 * 133.322
"""Mean element pressure (Pa) that wipes: 5 mmHg (Konya et al.)."""
WIPE_DISTANCE = 0.02
"""Pressed sliding (m) that removes a particle: one wipe."""
CENTRE_HALF_WIDTH = 0.01
"""Half-width (m, arc length) of the narrower band also reported: the strip under the cloth's two
middle rows of elements (2 x 21 mm) when it is centred."""
THRESHOLDS = (0.0, 100.0, 200.0, 333.0, 500.0, 667.0, 1000.0, 1333.0)
"""Wipe thresholds (Pa) at which every trial also reports what it would have removed (0 to 10 mmHg;
at 0 Pa: every particle the cloth touched while sliding 2 cm over it, the cloth's reach)."""
BURIED_DEPTH = 0.001
"""A grid point deeper than this (m) inside another capsule is under the skin, not on it."""


class Powder:
    """The powder particles on a scene's limb (module docstring) and how much the cloth has wiped.

    min_pressure (Pa) and wipe_distance (m) default to MIN_PRESSURE and WIPE_DISTANCE (read when
    the Powder is made).
    """

    def __init__(self, scene: scenes.Scene, *, min_pressure: float | None = None, wipe_distance: float | None = None):
        if scene.cover != "wet_cloth":
            raise ValueError("powder is wiped by a washcloth; the scene has none")
        self.min_pressure = float(MIN_PRESSURE if min_pressure is None else min_pressure)
        self.wipe_distance = float(WIPE_DISTANCE if wipe_distance is None else wipe_distance)
        if not (np.isfinite(self.min_pressure) and self.min_pressure >= 0 and self.wipe_distance > 0):
            raise ValueError(f"bad wipe rule: {self.min_pressure} Pa, {self.wipe_distance} m")
        capsules = scene.limb_capsules_world()
        rows = []
        for index, start, end in SEGMENTS[scene.limb]:
            length = np.linalg.norm(capsules[index, 3:6] - capsules[index, :3])
            radius = capsules[index, 6]
            low, high = sorted((start, end))
            steps = max(int(round((high - low) * length / SPACING)), 1)
            across = np.arange(-BAND_HALF_WIDTH, BAND_HALF_WIDTH + 1e-9, SPACING) / radius
            for fraction in np.linspace(low, high, steps + 1):
                rows += [(index, fraction, angle) for angle in across]
        particles = np.array(rows)
        self._index = particles[:, 0].astype(int)
        self._fraction = particles[:, 1]
        self._angle = particles[:, 2]
        depth = closest_on_segments(self.positions(capsules), capsules)[1]
        depth[np.arange(len(particles)), self._index] = np.inf
        visible = depth.min(axis=1) > -BURIED_DEPTH
        self._index, self._fraction, self._angle = self._index[visible], self._fraction[visible], self._angle[visible]
        self._radius = capsules[self._index, 6]
        self.drape = (0.5 * washcloth.ELEMENT_SIZE[1]) ** 2 / (2.0 * self._radius)
        """Depth (m) beneath an element's face that its cloth reaches at each particle (the sagitta)."""
        self.slid = np.zeros(len(self._index))
        """Pressed sliding (m) of the cloth over each particle so far."""
        self.history: list[tuple[np.ndarray, np.ndarray]] = []
        """Per tick: (pressure (Pa) of the element touching each particle, NaN where none; slide (m))."""
        self._cloth = washcloth.Washcloth(scene.model, scene.limb_geom_names)
        self._last: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.slid)

    def positions(self, capsules: np.ndarray) -> np.ndarray:
        """World positions (N, 3) of the particles on the limb `capsules` (3, 7), world frame."""
        p0, p1, radius = capsules[self._index, :3], capsules[self._index, 3:6], capsules[self._index, 6]
        axis = (p1 - p0) / np.linalg.norm(p1 - p0, axis=1, keepdims=True)
        up = np.array([0.0, 0.0, 1.0]) - axis[:, 2:3] * axis
        up /= np.linalg.norm(up, axis=1, keepdims=True)
        side = np.cross(axis, up)
        normal = np.cos(self._angle)[:, None] * up + np.sin(self._angle)[:, None] * side
        return p0 + self._fraction[:, None] * (p1 - p0) + radius[:, None] * normal

    @property
    def wiped(self) -> np.ndarray:
        """Whether each particle has been wiped off (N,)."""
        return self.slid >= self.wipe_distance

    @property
    def remaining(self) -> int:
        """Particles not yet wiped."""
        return int(np.count_nonzero(~self.wiped))

    @property
    def fraction_removed(self) -> float:
        """Fraction (0-1) of the visible particles wiped off so far."""
        return float(np.count_nonzero(self.wiped)) / max(len(self), 1)

    def fraction_removed_at(self, min_pressure: float, wipe_distance: float | None = None,
                            band_half_width: float = BAND_HALF_WIDTH) -> float:
        """The fraction that the same trial would have removed under another threshold (Pa), wipe
        distance (m; default this Powder's) and visible band (the particles within
        `band_half_width` (m, arc length) of the top line): the rule is passive, so the history
        decides it."""
        distance = self.wipe_distance if wipe_distance is None else wipe_distance
        slid = np.zeros(len(self))
        for pressure, slide in self.history:
            slid += np.where(pressure >= min_pressure, slide, 0.0)
        visible = self.arc <= band_half_width + 1e-9
        return float(np.count_nonzero((slid >= distance) & visible)) / max(int(np.count_nonzero(visible)), 1)

    @property
    def arc(self) -> np.ndarray:
        """Arc length (m) of each particle from the top line of its capsule (N,)."""
        return np.abs(self._angle) * self._radius

    def touching(self, scene: scenes.Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the particles are under the cloth now: their carrier-frame positions (N, 3), the
        element touching each (-1: none) and that element's pressure (Pa, NaN where none, so that
        no threshold, 0 Pa included, credits an untouched particle)."""
        cloth, data = self._cloth, scene.data
        origin, rotation = cloth.frame(data)
        local = (self.positions(scene.limb_capsules_world()) - origin) @ rotation
        element = cloth.element_at(local[:, :2])
        face = -(cloth.thickness - cloth.compressions(data))
        gap = face[np.maximum(element, 0)] - local[:, 2]
        element = np.where((element >= 0) & (gap <= self.drape), element, -1)
        pressure = np.where(element >= 0, cloth.pressures(data)[np.maximum(element, 0)], np.nan)
        return local, element, pressure

    def update(self, scene: scenes.Scene) -> None:
        """Wipe with the cloth where it is now; the slide is counted since the previous update."""
        local, _, pressure = self.touching(scene)
        last, self._last = self._last, local
        if last is None:
            return
        slide = np.linalg.norm(local[:, :2] - last[:, :2], axis=1)
        self.history.append((pressure, slide))
        self.slid += np.where(pressure >= self.min_pressure, slide, 0.0)
