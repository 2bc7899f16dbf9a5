"""Powder on a limb for the bathing trials, and the washcloth wiping it off.

The paper spreads powder along the path on the limb and counts a trial a success when the robot
"removed all visible powder". Here the powder is a grid of particles on the limb's skin:

- Where: on the segments the paper shows wiped (`SEGMENTS`: the lower leg, from the knee to
  where the leg's traversal ends before the ankle; the forearm and upper arm, wrist ->
  shoulder), every SPACING (1 cm) along the axis, and
  across the top of the limb every SPACING of arc length within BAND_HALF_WIDTH (2 cm) either
  side of its top line (the line of the surface under the upward normal of the axis, as in
  `capsim.scene.surface_pose`). That band is the visible powder: the upward-facing strip that a
  camera above the limb sees and that the cloth (8.5 cm wide) covers when it is centred.
  Particles ride on their capsule (they follow a moving limb). Grid points inside a neighbouring
  capsule (the first few cm of the shin under the thigh's rounded knee end, of the forearm under
  the upper arm's at the elbow) lie under the skin and carry no powder.
- Wiping: a wet cloth removes powder by sliding over it under pressure. A particle is in contact
  when it lies within the pad's footprint (its 11.5 x 8.5 cm bottom face, seen along the pad
  normal) and at most CONFORM_DEPTH (8 mm) beneath that face (the soft folded cloth drapes over
  the curved skin by about half its 15 mm thickness; a particle pressed into the pad counts too),
  while the pad presses with at least MIN_FORCE (1 N, the F/T force along the sensor normal).
  It is wiped once the pad has slid WIPE_DISTANCE (2 cm) over it in contact, summed over the
  updates (the slide is the particle's displacement in the pad's plane between updates).
"""

from __future__ import annotations

import numpy as np

from capsim import scene as scenes
from capsim.meshing import closest_on_segments

__all__ = ["BAND_HALF_WIDTH", "BURIED_DEPTH", "CONFORM_DEPTH", "MIN_FORCE", "SEGMENTS", "SPACING", "WIPE_DISTANCE",
           "Powder"]

SEGMENTS: dict[str, tuple[tuple[int, float, float], ...]] = {
    "leg": ((1, 0.0, scenes.TRAVERSALS["leg"][-1][2]),),
    "arm": ((1, 1.0, 0.0), (0, 1.0, 0.0)),
}
"""Powdered pieces of the limb: (capsule index, start fraction, end fraction), as scene.TRAVERSALS."""

SPACING = 0.01
"""Particle spacing (m) along the axis and across the band."""
BAND_HALF_WIDTH = 0.02
"""Half-width (m, arc length) of the visible band either side of the top line."""
CONFORM_DEPTH = 0.008
"""Depth (m) beneath the pad's bottom face that the cloth reaches."""
MIN_FORCE = 1.0
"""Normal force (N) the pad must press with to wipe."""
WIPE_DISTANCE = 0.02
"""Sliding (m) in contact that removes a particle."""
BURIED_DEPTH = 0.001
"""A grid point deeper than this (m) inside another capsule is under the skin, not on it."""
PAD_GEOM = "washcloth"


class Powder:
    """The powder particles on a scene's limb (module docstring) and how much the cloth has wiped."""

    def __init__(self, scene: scenes.Scene):
        if scene.attachment != "washcloth":
            raise ValueError("powder is wiped by a washcloth; the scene has none")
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
        self.slid = np.zeros(len(self._index))
        """Sliding (m) of the pad in contact over each particle so far."""
        self._pad = scene.model.geom(PAD_GEOM).id
        self._half = scene.model.geom_size[self._pad]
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
        return self.slid >= WIPE_DISTANCE

    @property
    def remaining(self) -> int:
        """Particles not yet wiped."""
        return int(np.count_nonzero(~self.wiped))

    def update(self, scene: scenes.Scene) -> None:
        """Wipe with the pad where it is now; the slide is counted since the previous update."""
        rotation = scene.data.geom_xmat[self._pad].reshape(3, 3)
        local = (self.positions(scene.limb_capsules_world()) - scene.data.geom_xpos[self._pad]) @ rotation
        last, self._last = self._last, local
        if last is None or scene.ft_force()[2] < MIN_FORCE:
            return
        depth = -self._half[2] - local[:, 2]
        contact = (
            (np.abs(local[:, 0]) <= self._half[0]) & (np.abs(local[:, 1]) <= self._half[1]) & (depth <= CONFORM_DEPTH)
        )
        self.slid[contact] += np.linalg.norm(local[contact, :2] - last[contact, :2], axis=1)
