"""The gown sleeve over a dressing trial: how much its opening has to spare around the limb
(`sleeve_slack`) and the watch that tells when it snags or slips off (`Sleeve`)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull

from capsim.world import scene as scenes

__all__ = ["Sleeve", "sleeve_slack"]


def sleeve_slack(scene: scenes.Scene, radius: float, samples: int = 48) -> float | None:
    """Perimeter (m) the sleeve's opening has to spare around the limb where it is now; None when
    no part of the limb crosses the opening's plane.

    The opening is fabric of fixed perimeter 2 pi `radius` (woven cloth barely stretches), held
    by the robot at its top (the point of the ring nearest the tool). It can take any shape, so
    it passes over the limb as long as a loop of that perimeter from the grip point can enclose
    the limb's cross-section in the opening's plane: the shortest such loop is the perimeter of
    the convex hull of the grip point and the cross-section. The cross-section of each capsule is
    the union of the discs its spheres cut from the plane, sampled along its axis.
    """
    opening = scene.site_pose(scenes.SLEEVE_SITE)
    centre, normal, axes = opening[:3, 3], opening[:3, 0], opening[:3, 1:3]
    grip = centre + radius * opening[:3, 2]
    t = np.linspace(0.0, 1.0, samples)[:, None]
    angles = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles)])
    points = [(grip - centre) @ axes]
    for capsule in scene.limb_capsules_world():
        spheres = capsule[:3] + t * (capsule[3:6] - capsule[:3])
        depth = (spheres - centre) @ normal
        cut = np.abs(depth) < capsule[6]
        if not cut.any():
            continue
        discs = np.sqrt(capsule[6] ** 2 - depth[cut] ** 2)
        middles = (spheres[cut] - centre) @ axes
        points.append((middles[:, None, :] + discs[:, None, None] * circle).reshape(-1, 2))
    if len(points) == 1:
        return None
    return 2.0 * math.pi * radius - float(ConvexHull(np.vstack(points)).area)


class Sleeve:
    """Watches the gown sleeve over a trial (`sleeve_slack`): it snags where the limb's
    cross-section no longer fits through its opening, and slips off where, once the limb has
    entered it, no part of the limb crosses the opening any more."""

    def __init__(self, radius: float = scenes.SLEEVE_RADIUS) -> None:
        self.radius = float(radius)
        self.slack = math.inf
        """Smallest spare perimeter so far (m)."""
        self.entered = False
        """Whether the limb has entered the opening."""
        self.failure: str | None = None
        """None, "snag" or "slipped off"."""

    def update(self, scene: scenes.Scene) -> str | None:
        """Check the sleeve where it is now; returns the failure, if any, so far."""
        slack = sleeve_slack(scene, self.radius)
        inside = slack is not None
        self.entered |= inside
        if inside:
            self.slack = min(self.slack, slack)
        if self.failure is None and inside and slack < 0.0:
            self.failure = "snag"
        elif self.failure is None and self.entered and not inside:
            self.failure = "slipped off"
        return self.failure
