"""Random limb geometries around the sensor, for fitting and validating the fast path.

Each sample is a limb (capsules in the sensor frame) placed from the sensor's point of view:
lateral offset, pitch and yaw of the limb's axis, then the limb is pushed along the sensor
normal until its surface is `gap` below the closest point of the electrode plate. Three
kinds: a straight limb, a limb bent at a joint under the sensor (elbow, knee) and a limb
ending under the sensor (hand, foot, top of the shoulder).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capsim.sensing import layout

KINDS = ("straight", "bent", "end")


@dataclass(frozen=True)
class PoseRanges:
    """Ranges of the random limb poses (SI units); the defaults are the validation ranges."""

    gap: tuple[float, float] = (0.005, 0.15)
    log_gap: bool = False
    """Draw the gap log-uniformly (denser near the sensor) instead of uniformly."""
    lateral: tuple[float, float] = (-0.10, 0.10)
    pitch: tuple[float, float] = (-np.pi / 8, np.pi / 8)
    yaw: tuple[float, float] = (-np.pi / 8, np.pi / 8)
    radius: tuple[float, float] = (0.03, 0.08)
    bend: tuple[float, float] = (np.radians(20), np.radians(40))
    joint_offset: tuple[float, float] = (-0.06, 0.06)
    """Axial position of the joint or the limb's end relative to the sensor centre."""
    kind_weights: tuple[float, float, float] = (0.5, 0.3, 0.2)


TRAINING_RANGES = PoseRanges(
    gap=(0.004, 0.18), log_gap=True, lateral=(-0.13, 0.13), pitch=(-0.5, 0.5), yaw=(-0.5, 0.5),
    radius=(0.025, 0.09), bend=(0.0, np.radians(50)), joint_offset=(-0.09, 0.09),
)


def sample_limb(rng: np.random.Generator, ranges: PoseRanges = PoseRanges()) -> tuple[str, np.ndarray]:
    """One random limb: its kind and capsules (M, 7) in the sensor frame."""
    kind = KINDS[rng.choice(3, p=np.array(ranges.kind_weights) / sum(ranges.kind_weights))]
    radius = rng.uniform(*ranges.radius)
    offset = rng.uniform(*ranges.joint_offset)
    # Limb frame: axis along x, the sensor-side surface at z = 0 before placement.
    if kind == "straight":
        points = np.array([[-0.25 + offset, 0, 0], [0.25 + offset, 0, 0]])
        radii = [radius]
    elif kind == "bent":
        bend = rng.uniform(*ranges.bend) * rng.choice([-1.0, 1.0])
        plane = rng.uniform(0, np.pi)  # bend direction around the axis (0: sideways)
        direction = np.array([np.cos(bend), np.sin(bend) * np.cos(plane), np.sin(bend) * np.sin(plane)])
        joint = np.array([offset, 0, 0])
        points = np.array([joint - [0.28, 0, 0], joint, joint + 0.26 * direction])
        radii = [radius, radius * rng.uniform(0.75, 1.0)]
    else:
        end = np.array([offset, 0, 0]) * rng.choice([-1.0, 1.0])
        far = end + (np.array([0.35, 0, 0]) if end[0] <= 0 else np.array([-0.35, 0, 0]))
        points = np.array([far, end])
        radii = [radius]
    capsules = np.array([[*points[k], *points[k + 1], radii[k]] for k in range(len(radii))])
    capsules[:, [2, 5]] -= radius  # axis one radius below z = 0
    return kind, _place(capsules, rng, ranges)


def _place(capsules: np.ndarray, rng: np.random.Generator, ranges: PoseRanges) -> np.ndarray:
    """Rotate and shift a limb (built along x, top at z = 0) into the sensor frame."""
    pitch, yaw = rng.uniform(*ranges.pitch), rng.uniform(*ranges.yaw)
    lateral = rng.uniform(*ranges.lateral)
    if ranges.log_gap:
        gap = float(np.exp(rng.uniform(*np.log(ranges.gap))))
    else:
        gap = rng.uniform(*ranges.gap)
    rotation = _rot_z(yaw) @ _rot_y(pitch)
    placed = capsules.copy()
    for s in (slice(0, 3), slice(3, 6)):
        placed[:, s] = placed[:, s] @ rotation.T + [0.0, lateral, 0.0]
    for _ in range(6):  # shift along the sensor normal until the clearance is the gap
        placed[:, [2, 5]] += plate_gap(placed) - gap
    return placed


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def plate_gap(capsules: np.ndarray) -> float:
    """Clearance between the electrode plate and the limb surface (M, 7 capsules), m."""
    return float(layout.plate_clearance(np.asarray(capsules, dtype=float)).min())

