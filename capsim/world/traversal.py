"""Paths along limbs: where the sensor travels over an arm or a leg, and the data-collection
locations, as sensor poses above a limb's capsules (world frame).

Sensor poses along a limb (`surface_pose`) follow the shared convention: the sensor x axis runs
along the limb axis in the direction of travel (towards the shoulder on the arm, towards the
ankle on the leg), z is the limb's upward normal (perpendicular to the axis, in the vertical
plane through it), and the origin sits `height` above the capsule surface along z.
"""

from __future__ import annotations

import numpy as np

from capsim.geometry import check_capsules
from capsim.world import human

__all__ = [
    "COLLECTION_LOCATIONS", "LIMB_LOCATIONS", "TRAVERSALS", "axis_points", "location_pose", "start_pose",
    "surface_pose", "traversal_length", "traversal_pose", "traversal_poses", "traversal_progress", "travel_direction",
]

TRAVERSALS: dict[str, tuple[tuple[int, float, float], ...]] = {
    "arm": ((2, 0.5, 0.0), (1, 1.0, 0.0), (0, 1.0, 0.0)),
    "leg": ((0, 0.2, 1.0), (1, 0.0, 0.85)),
}
"""Path of the tool along a limb: (capsule index, start fraction, end fraction) per segment,
fractions from the capsule's proximal end. Arm: hand centre -> wrist -> elbow -> shoulder.
Leg: thigh (20 % from the hip) -> knee -> towards the ankle, ending 15 % of the shin before it,
where the front edge of the 11.5 cm plate reaches the ankle (beyond, the plate would run onto
the rising foot; the bathing task's stall rule, `capsim.loop.task.Bathing.stalled`, ends a traverse
that the IK's collision margin holds short of it)."""

COLLECTION_LOCATIONS: dict[str, tuple[int, float]] = {
    "wrist": (1, 0.9),
    "forearm": (1, 0.5),
    "upper_arm": (0, 0.5),
    "ankle": (1, 0.8),
    "shin": (1, 0.5),
    "knee": (0, 0.95),
}
"""Data-collection locations: (capsule index, fraction from the proximal end)."""
LIMB_LOCATIONS = {"arm": ("wrist", "forearm", "upper_arm"), "leg": ("ankle", "shin", "knee")}


def travel_direction(limb: str) -> float:
    """+1 where the tool travels proximal -> distal (leg), -1 for distal -> proximal (arm)."""
    start, end = TRAVERSALS[limb][0][1:]
    return 1.0 if end > start else -1.0


def _check_capsules(capsules: np.ndarray) -> np.ndarray:
    return check_capsules(capsules, batched=False, positive_radii=False)


def surface_pose(capsule: np.ndarray, fraction: float, height: float, direction: float) -> np.ndarray:
    """World sensor pose (4x4) `height` above the point at `fraction` along a capsule's axis.

    x runs along the axis (direction +1: proximal -> distal, -1: distal -> proximal), z is the
    upward normal to the axis, and the origin is height above the capsule surface along z.
    """
    capsule = np.asarray(capsule, dtype=float)
    if capsule.shape != (7,) or not np.all(np.isfinite(capsule)):
        raise ValueError(f"a capsule is 7 finite numbers, got {capsule!r}")
    if not (np.isfinite(fraction) and np.isfinite(height)) or direction not in (1.0, -1.0):
        raise ValueError(f"bad fraction {fraction}, height {height} or direction {direction}")
    p0, p1, radius = capsule[:3], capsule[3:6], capsule[6]
    axis = p1 - p0
    length = np.linalg.norm(axis)
    if length == 0.0:
        raise ValueError("a capsule of zero length has no axis")
    x = direction * axis / length
    up = np.array([0.0, 0.0, 1.0])
    z = up - (up @ x) * x
    if np.linalg.norm(z) < 1e-6:
        raise ValueError("a vertical limb segment has no upward normal")
    z /= np.linalg.norm(z)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = p0 + fraction * axis + (radius + height) * z
    return pose


def traversal_poses(capsules: np.ndarray, limb: str, height: float, samples_per_segment: int = 5) -> np.ndarray:
    """Sensor poses (N, 4, 4) along the limb's traversal, `samples_per_segment` per segment.

    Each segment is sampled from its start to its end fraction inclusive, so a joint (elbow,
    knee) appears twice: once aligned with each of the two capsules that meet there.
    """
    capsules = _check_capsules(capsules)
    if limb not in TRAVERSALS:
        raise ValueError(f"unknown limb {limb!r}; expected one of {tuple(TRAVERSALS)}")
    if samples_per_segment < 2:
        raise ValueError(f"samples_per_segment must be at least 2, got {samples_per_segment}")
    direction = travel_direction(limb)
    return np.stack(
        [
            surface_pose(capsules[index], fraction, height, direction)
            for index, start, end in TRAVERSALS[limb]
            for fraction in np.linspace(start, end, samples_per_segment)
        ]
    )


def _segment_lengths(capsules: np.ndarray, limb: str) -> np.ndarray:
    """Length (m) along the limb axis of each traversal segment."""
    return np.array(
        [abs(end - start) * np.linalg.norm(capsules[i, 3:6] - capsules[i, :3]) for i, start, end in TRAVERSALS[limb]]
    )


def traversal_length(capsules: np.ndarray, limb: str) -> float:
    """Length (m) of the limb's traversal along the limb axis."""
    capsules = _check_capsules(capsules)
    if limb not in TRAVERSALS:
        raise ValueError(f"unknown limb {limb!r}; expected one of {tuple(TRAVERSALS)}")
    return float(_segment_lengths(capsules, limb).sum())


def traversal_pose(capsules: np.ndarray, limb: str, distance: float, height: float) -> np.ndarray:
    """Sensor pose (4x4) `height` above the traversal, `distance` (m) along it from its start.

    Distances are measured along the limb axis and clamped to [0, traversal_length]; at a joint
    the pose belongs to the segment that ends there.
    """
    total = traversal_length(capsules, limb)
    if not np.isfinite(distance):
        raise ValueError(f"distance must be finite, got {distance}")
    lengths = _segment_lengths(np.asarray(capsules, dtype=float), limb)
    distance = min(max(distance, 0.0), total)
    segment = min(int(np.searchsorted(np.cumsum(lengths) + 1e-12, distance)), len(lengths) - 1)
    index, start, end = TRAVERSALS[limb][segment]
    along = (distance - lengths[:segment].sum()) / lengths[segment]
    return surface_pose(capsules[index], start + along * (end - start), height, travel_direction(limb))


def traversal_progress(capsules: np.ndarray, limb: str, point: np.ndarray) -> float:
    """Distance (m) along the traversal, from its start, of the traversal axis point closest to `point`.

    The traversal's axis is the polyline of its segments' axis pieces (hand centre -> wrist ->
    elbow -> shoulder, or thigh -> knee -> ankle); the result lies in [0, traversal_length].
    """
    capsules = _check_capsules(capsules)
    if limb not in TRAVERSALS:
        raise ValueError(f"unknown limb {limb!r}; expected one of {tuple(TRAVERSALS)}")
    point = np.asarray(point, dtype=float)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"a point is 3 finite numbers, got {point!r}")
    ends = axis_points(capsules, limb).reshape(-1, 2, 3)
    axes = ends[:, 1] - ends[:, 0]
    lengths = np.linalg.norm(axes, axis=1)
    along = np.clip(np.einsum("ij,ij->i", point - ends[:, 0], axes) / np.maximum(lengths, 1e-12) ** 2, 0.0, 1.0)
    gaps = np.linalg.norm(ends[:, 0] + along[:, None] * axes - point, axis=1)
    closest = int(np.argmin(gaps))
    return float(lengths[:closest].sum() + along[closest] * lengths[closest])


def location_pose(capsules: np.ndarray, location: str, height: float) -> np.ndarray:
    """Sensor pose (4x4) `height` above a data-collection location (see COLLECTION_LOCATIONS)."""
    capsules = _check_capsules(capsules)
    if location not in COLLECTION_LOCATIONS:
        raise ValueError(f"unknown location {location!r}; expected one of {tuple(COLLECTION_LOCATIONS)}")
    limb = "arm" if location in LIMB_LOCATIONS["arm"] else "leg"
    index, fraction = COLLECTION_LOCATIONS[location]
    return surface_pose(capsules[index], fraction, height, travel_direction(limb))


def start_pose(capsules: np.ndarray, posture: str, height: float) -> np.ndarray:
    """Sensor pose (4x4) where a run starts, `height` above the limb: the start of the traversal,
    or for the data-collection postures the first location of the limb (wrist or ankle)."""
    limb = human.posture_limb(posture)
    if posture.startswith("collection"):
        return location_pose(capsules, LIMB_LOCATIONS[limb][0], height)
    return traversal_pose(capsules, limb, 0.0, height)


def axis_points(capsules: np.ndarray, limb: str) -> np.ndarray:
    """Start and end points on the limb axis of each traversal segment, (2 * segments, 3)."""
    return np.array(
        [
            capsules[index, :3] + fraction * (capsules[index, 3:6] - capsules[index, :3])
            for index, start, end in TRAVERSALS[limb]
            for fraction in (start, end)
        ]
    )
