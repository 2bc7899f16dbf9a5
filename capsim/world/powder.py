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

Particles are laid out to EXTENDED_HALF_WIDTH (3 cm) either side of the top line; success asks
for the ±2 cm band, and every trial also reports the ±1 and ±3 cm bands.

The wipe rule (`Powder.update`, every control tick), the peers' convention of wiping by contact
(Assistive Gym's bed bathing marks a target cleaned when a tool contact point comes within
2.5 cm of it, with no force threshold; King et al. 2010, a robot giving bed baths, removed over
96 % of the debris at under 3 N): a particle is wiped by the washcloth (`capsim.world.washcloth`,
a MuJoCo flex) when
- it lies under one of the flex's triangles that touches the skin now (the particle's
  projection on the triangle falls inside it), and
- that triangle presses the skin with a pressure (its contact's normal force over its area,
  `capsim.world.washcloth.ELEMENT_AREA`) of at least `min_pressure` (default MIN_PRESSURE = 0 Pa:
  touching), and
- the cloth slides over it: the triangle's centroid's displacement relative to the particle,
  summed over the ticks in which both hold, reaches WIPE_DISTANCE (2 cm).

The pressure of the old rule, 5 mmHg (667 Pa, Konya et al. 2022, "Combination of minimum wiping
pressure and number of wipings that can remove pseudo-skin dirt", and BMC Nursing 22:18, 2023:
aqueous pseudo-dirt removed almost completely by one wipe at >= 5 mmHg, their lowest level) is
not a measured minimum for a dry powder on a wet cloth; it stays visible as one of THRESHOLDS.
WIPE_DISTANCE = 2 cm: one wipe drags the pressed towel across the dirt; a hand presses a folded
towel over a finger-width patch (~2 cm).

`Powder.fraction_removed` (wiped particles / visible particles, 0-1) is the continuous metric;
`Powder.history` keeps each tick's per-particle pressure and slide so that the outcome under any
other threshold can be recomputed without rerunning (`fraction_removed_at`).
"""

from __future__ import annotations

import numpy as np

from capsim.sensing.meshing import closest_on_segments
from capsim.world import scene as scenes
from capsim.world import traversal, washcloth

__all__ = ["BAND_HALF_WIDTH", "BANDS", "BURIED_DEPTH", "CENTRE_HALF_WIDTH", "EXTENDED_HALF_WIDTH", "KONYA_PRESSURE",
           "MIN_PRESSURE", "SEGMENTS", "SPACING", "THRESHOLDS", "WIPE_DISTANCE", "Powder"]

SEGMENTS: dict[str, tuple[tuple[int, float, float], ...]] = {
    "leg": ((1, 0.0, traversal.TRAVERSALS["leg"][-1][2]),),
    "arm": ((1, 1.0, 0.0), (0, 1.0, 0.0)),
}
"""Powdered pieces of the limb: (capsule index, start fraction, end fraction), as scene.TRAVERSALS."""

SPACING = 0.01
"""Particle spacing (m) along the axis and across the band."""
BAND_HALF_WIDTH = 0.02
"""Half-width (m, arc length) of the visible band either side of the top line."""
MIN_PRESSURE = 0.0
"""Contact pressure (Pa) that wipes: any touch (the peers' convention)."""
KONYA_PRESSURE = 5.0 * 133.322
"""5 mmHg (Pa): the lowest wiping pressure Konya et al. tested, reported beside the default."""
WIPE_DISTANCE = 0.02
"""Pressed sliding (m) that removes a particle: one wipe."""
CENTRE_HALF_WIDTH = 0.01
"""Half-width (m, arc length) of the narrower band also reported."""
EXTENDED_HALF_WIDTH = 0.03
"""Half-width (m, arc length) of the wider band also reported, and of the powder laid out."""
BANDS = (CENTRE_HALF_WIDTH, BAND_HALF_WIDTH, EXTENDED_HALF_WIDTH)
"""The bands every trial reports (m, arc length either side of the top line)."""
THRESHOLDS = (0.0, 100.0, 200.0, 333.0, 500.0, 667.0, 1000.0, 1333.0)
"""Wipe thresholds (Pa) at which every trial also reports what it would have removed (0 to 10 mmHg)."""
BURIED_DEPTH = 0.001
"""A grid point deeper than this (m) inside another capsule is under the skin, not on it."""


class Powder:
    """The powder particles on a scene's limb (module docstring) and how much the cloth has wiped.

    min_pressure (Pa) and wipe_distance (m) default to MIN_PRESSURE and WIPE_DISTANCE (read when
    the Powder is made).
    """

    def __init__(self, scene: scenes.Scene, *, min_pressure: float | None = None, wipe_distance: float | None = None):
        if scene.cloth is None:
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
            across = np.arange(-EXTENDED_HALF_WIDTH, EXTENDED_HALF_WIDTH + 1e-9, SPACING) / radius
            for fraction in np.linspace(low, high, steps + 1):
                rows += [(index, fraction, angle) for angle in across]
        particles = np.array(rows)
        self._index = particles[:, 0].astype(int)
        self._fraction = particles[:, 1]
        self._angle = particles[:, 2]
        depth = closest_on_segments(self.positions(capsules), capsules)[1]
        depth[np.arange(len(particles)), self._index] = np.inf
        buried = depth.min(axis=1) <= -BURIED_DEPTH
        self._index, self._fraction, self._angle = self._index[~buried], self._fraction[~buried], self._angle[~buried]
        self._radius = capsules[self._index, 6]
        self.visible = self.arc <= BAND_HALF_WIDTH + 1e-9
        """Whether each particle is in the band that success asks to be wiped."""
        self.slid = np.zeros(len(self._index))
        """Sliding (m) of the touching cloth over each particle so far, at `min_pressure`."""
        self.history: list[tuple[np.ndarray, np.ndarray]] = []
        """Per tick: (pressure (Pa) of the triangle touching each particle, NaN where none; slide (m))."""
        self.touching_ticks: list[bool] = []
        """Per tick: whether the cloth touched the skin."""
        self._cloth = scene.cloth
        self._triangles = scene.cloth.triangles
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        """The particles in the band that success asks to be wiped."""
        return int(np.count_nonzero(self.visible))

    def positions(self, capsules: np.ndarray) -> np.ndarray:
        """World positions (N, 3) of all the particles on the limb `capsules` (3, 7), world frame."""
        p0, p1, radius = capsules[self._index, :3], capsules[self._index, 3:6], capsules[self._index, 6]
        axis = (p1 - p0) / np.linalg.norm(p1 - p0, axis=1, keepdims=True)
        up = np.array([0.0, 0.0, 1.0]) - axis[:, 2:3] * axis
        up /= np.linalg.norm(up, axis=1, keepdims=True)
        side = np.cross(axis, up)
        normal = np.cos(self._angle)[:, None] * up + np.sin(self._angle)[:, None] * side
        return p0 + self._fraction[:, None] * (p1 - p0) + radius[:, None] * normal

    @property
    def arc(self) -> np.ndarray:
        """Arc length (m) of each particle from the top line of its capsule (N,)."""
        return np.abs(self._angle) * self._radius

    @property
    def wiped(self) -> np.ndarray:
        """Whether each particle has been wiped off (N,)."""
        return self.slid >= self.wipe_distance

    @property
    def remaining(self) -> int:
        """Particles of the success band not yet wiped."""
        return int(np.count_nonzero(self.visible & ~self.wiped))

    @property
    def fraction_removed(self) -> float:
        """Fraction (0-1) of the success band's particles wiped off so far."""
        return float(np.count_nonzero(self.visible & self.wiped)) / max(len(self), 1)

    @property
    def contact_fraction(self) -> float:
        """Fraction (0-1) of the ticks so far in which the cloth touched the skin."""
        return float(np.mean(self.touching_ticks)) if self.touching_ticks else 0.0

    def slid_at(self, min_pressure: float) -> np.ndarray:
        """Each particle's sliding (m) under the cloth at another threshold (Pa), from the history."""
        slid = np.zeros(len(self.slid))
        for pressure, slide in self.history:
            slid += np.where(pressure >= min_pressure, slide, 0.0)
        return slid

    def fraction_removed_at(self, min_pressure: float, wipe_distance: float | None = None,
                            band_half_width: float = BAND_HALF_WIDTH) -> float:
        """The fraction that the same trial would have removed under another threshold (Pa), wipe
        distance (m; default this Powder's) and band (the particles within `band_half_width` (m, arc
        length) of the top line): the rule is passive, so the history decides it."""
        distance = self.wipe_distance if wipe_distance is None else wipe_distance
        band = self.arc <= band_half_width + 1e-9
        return float(np.count_nonzero((self.slid_at(min_pressure) >= distance) & band)) / max(int(band.sum()), 1)

    def removed_by_arc(self, min_pressure: float | None = None) -> dict[str, float]:
        """Fraction wiped against the distance from the top line: {arc (cm): fraction of the
        particles at that arc length, to the nearest SPACING}, at a threshold (Pa; default this
        Powder's)."""
        wiped = self.slid_at(self.min_pressure if min_pressure is None else min_pressure) >= self.wipe_distance
        rings = np.round(self.arc / SPACING).astype(int)
        return {f"{ring * SPACING * 100:g}": float(wiped[rings == ring].mean()) for ring in np.unique(rings)}

    def touching(self, scene: scenes.Scene) -> tuple[np.ndarray, np.ndarray]:
        """Where the cloth touches the particles now: the triangle over each particle that touches the
        skin (-1: none) and its contact pressure (Pa, NaN where none, so that no threshold, 0 Pa
        included, credits an untouched particle)."""
        return self._under_cloth(scene, self._cloth.contacts(scene.data), self.positions(scene.limb_capsules_world()))

    def _under_cloth(self, scene: scenes.Scene, contacts: tuple[np.ndarray, np.ndarray, np.ndarray],
                     particles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`touching` for the cloth's `contacts` now (`Washcloth.contacts`) and the particles' world positions."""
        cloth, data = self._cloth, scene.data
        elements, _, forces = contacts
        over = np.full(len(particles), -1)
        pressure = np.full(len(particles), np.nan)
        if len(elements) == 0:
            return over, pressure
        touched, combined = np.unique(elements, return_inverse=True)
        force = np.bincount(combined, weights=forces)
        corners = cloth.positions(data)[self._triangles[touched]]  # (T, 3, 3)
        a, u, v = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
        normal = np.cross(u, v)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        rel = particles[:, None, :] - a[None]  # (N, T, 3)
        height = np.abs(np.einsum("ntk,tk->nt", rel, normal))
        uu, uv, vv = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
        ru, rv = np.einsum("ntk,tk->nt", rel, u), np.einsum("ntk,tk->nt", rel, v)
        det = uu * vv - uv**2
        beta, gamma = (vv * ru - uv * rv) / det, (uu * rv - uv * ru) / det
        inside = (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1) & (height <= cloth.thickness)
        hit = inside.any(axis=1)
        first = np.argmax(inside, axis=1)
        over[hit] = touched[first[hit]]
        pressure[hit] = np.maximum(force[first[hit]], 0.0) / washcloth.ELEMENT_AREA
        return over, pressure

    def update(self, scene: scenes.Scene) -> None:
        """Wipe with the cloth where it is now; the slide is counted since the previous update."""
        contacts = self._cloth.contacts(scene.data)
        particles = self.positions(scene.limb_capsules_world())
        over, pressure = self._under_cloth(scene, contacts, particles)
        vertices = self._cloth.positions(scene.data)
        self.touching_ticks.append(bool(len(contacts[0])))
        last, self._last = self._last, (vertices, particles)
        if last is None:
            return
        triangles = self._triangles[np.maximum(over, 0)]
        moved = (vertices[triangles] - last[0][triangles]).mean(axis=1) - (particles - last[1])
        slide = np.where(over >= 0, np.linalg.norm(moved, axis=1), 0.0)
        self.history.append((pressure, slide))
        self.slid += np.where(pressure >= self.min_pressure, slide, 0.0)
