"""Geometry shared by every part of capsim: capsules, frames, poses and the label pose L(y).

A capsule is [x0, y0, z0, x1, y1, z1, radius]: the points within `radius` of the segment
from (x0, y0, z0) to (x1, y1, z1). A limb is an array (..., M, 7) of capsules. A pose is a
4 x 4 homogeneous transform [R | t], mapping its own frame's coordinates into its parent's.

This module imports nothing from capsim but its constants.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "capsule_distance",
    "capsule_distance_grid",
    "capsules_in_frame",
    "capsules_to_parent",
    "check_capsules",
    "check_pose",
    "label_pose",
    "limb_distance",
    "pose_error",
]


def check_capsules(capsules, *, batched: bool = True, positive_radii: bool = True) -> np.ndarray:
    """The capsules as a float array, checked: shape (..., M, 7) ((M, 7) unless `batched`),
    finite, and (with `positive_radii`) radii > 0. Raises ValueError otherwise."""
    capsules = np.asarray(capsules, dtype=float)
    if capsules.ndim < 2 or capsules.shape[-1] != 7 or (not batched and capsules.ndim != 2):
        raise ValueError(f"capsules must have shape ({'..., ' if batched else ''}M, 7), got {capsules.shape}")
    if not np.isfinite(capsules).all():
        raise ValueError("capsules contain NaN or infinite values")
    if positive_radii and (capsules[..., 6] <= 0).any():
        raise ValueError("capsule radii must be positive")
    return capsules


def check_pose(pose, what: str = "a target pose") -> np.ndarray:
    """The pose as a float (4, 4) array, checked: finite, with a proper rotation (orthonormal,
    det +1, to 1e-6). Raises ValueError naming `what` otherwise."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError(f"{what} is a finite 4x4 matrix, got shape {pose.shape}")
    rotation = pose[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise ValueError(f"{what} needs a proper rotation (orthonormal, det +1)")
    return pose


def pose_error(current: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle (rad) between two 4x4 poses."""
    relative = current[:3, :3].T @ target[:3, :3]
    cosine = np.clip(0.5 * (np.trace(relative) - 1.0), -1.0, 1.0)
    return float(np.linalg.norm(target[:3, 3] - current[:3, 3])), float(np.arccos(cosine))


def capsule_distance(points: np.ndarray, capsules: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest axis parameter t in [0, 1] and signed surface distance of points to capsules.

    points (..., 3) and capsules (..., 7) broadcast against each other; both results have the
    broadcast shape. The closest axis point is start + t (end - start); the distance is
    negative inside the capsule. A zero-length capsule is a sphere (t = 0).
    """
    start, axis, radius = capsules[..., :3], capsules[..., 3:6] - capsules[..., :3], capsules[..., 6]
    offset = points - start
    length_sq = np.maximum(np.sum(axis * axis, -1), 1e-300)
    along = np.clip(np.sum(offset * axis, -1) / length_sq, 0.0, 1.0)
    closest = offset - along[..., None] * axis
    return along, np.sqrt(np.add.reduce(closest * closest, axis=-1)) - radius


def capsule_distance_grid(points: np.ndarray, capsules: np.ndarray,
                          points_sq: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`capsule_distance` of every point (P, 3) to every capsule of many limbs (N, M, 7), as
    (distance, t), each (M, N, P): the same quantity arranged for speed (3-4 times faster there).
    `points_sq` are the points' squared norms (P,), where the caller keeps them.

    The dot products with the points are one matrix product, in double precision (squares of
    ~0.3 m coordinates are differenced down to millimetres), the rest is elementwise; the
    result agrees with `capsule_distance` to ~1e-15 m. Every step runs along the points, on
    contiguous arrays, with each capsule's own terms as a column.
    """
    n, m = capsules.shape[:2]
    flat = np.asarray(capsules, dtype=float).transpose(1, 0, 2).reshape(m * n, 7)
    ends = np.concatenate([flat[:, :3], flat[:, 3:6] - flat[:, :3]])  # each capsule's start a, then its axis d
    a, d = ends[: n * m], ends[n * m:]
    dots = ends @ points.T  # each capsule's start and axis . every point
    a_dot_p, rel_d = dots[: n * m], dots[n * m:]
    squares = (ends * ends).sum(axis=1)[:, None]  # |a|^2, then |d|^2
    length_sq = np.maximum(squares[n * m:], 1e-30)
    rel_d -= (a * d).sum(axis=1)[:, None]  # (p - a) . d
    a_dot_p += a_dot_p  # 2 p . a (exact, and faster than a product with a scalar)
    rel_sq = np.subtract((points**2).sum(axis=1) if points_sq is None else points_sq, a_dot_p, out=a_dot_p)
    rel_sq += squares[: n * m]  # |p - a|^2
    t = np.divide(rel_d, length_sq)
    t.clip(0.0, 1.0, out=t)
    rel_d += rel_d
    dist = np.multiply(t, length_sq)
    np.subtract(rel_d, dist, out=dist)
    dist *= t
    np.subtract(rel_sq, dist, out=dist)
    dist.clip(0.0, np.inf, out=dist)
    np.sqrt(dist, out=dist)
    dist -= flat[:, 6:]
    shape = (m, n, len(points))
    return dist.reshape(shape), t.reshape(shape)


def limb_distance(points: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """Signed distance (..., P) from points (..., P, 3) to the union of capsules (..., M, 7)."""
    points, capsules = np.asarray(points, dtype=float), np.asarray(capsules, dtype=float)
    return capsule_distance(points[..., :, None, :], capsules[..., None, :, :])[1].min(axis=-1)


def capsules_in_frame(capsules: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Capsules (..., 7) given in a parent frame, expressed in the frame of `pose` (4, 4)."""
    out = np.array(capsules, dtype=float)
    rotation, origin = pose[:3, :3], pose[:3, 3]
    out[..., :3] = (capsules[..., :3] - origin) @ rotation
    out[..., 3:6] = (capsules[..., 3:6] - origin) @ rotation
    return out


def capsules_to_parent(capsules: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Capsules (..., 7) given in the frame of `pose` (4, 4), expressed in its parent frame."""
    out = np.array(capsules, dtype=float)
    rotation, translation = pose[:3, :3], pose[:3, 3]
    out[..., :3] = capsules[..., :3] @ rotation.T + translation
    out[..., 3:6] = capsules[..., 3:6] @ rotation.T + translation
    return out


def rigid_inverse(pose: np.ndarray) -> np.ndarray:
    """The inverse (4, 4) of a rigid transform `pose` (4, 4): [R^T | -R^T t]."""
    inverse = np.eye(4)
    inverse[:3, :3] = pose[:3, :3].T
    inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inverse


def label_pose(y: np.ndarray) -> np.ndarray:
    """L(y) (..., 4, 4): the sensor at label-space points y (..., 4) = (p_y, p_z, theta_y,
    theta_z) in the limb location's frame, [Ry(theta_y) Rz(theta_z) | (0, p_y, p_z)]."""
    y = np.asarray(y, dtype=float)
    cy, sy, cz, sz = np.cos(y[..., 2]), np.sin(y[..., 2]), np.cos(y[..., 3]), np.sin(y[..., 3])
    pose = np.zeros((*y.shape[:-1], 4, 4))
    pose[..., 0, :3] = np.stack([cy * cz, -cy * sz, sy], axis=-1)
    pose[..., 1, :3] = np.stack([sz, cz, np.zeros_like(cz)], axis=-1)
    pose[..., 2, :3] = np.stack([-sy * cz, sy * sz, cy], axis=-1)
    pose[..., 1:3, 3] = y[..., :2]
    pose[..., 3, 3] = 1.0
    return pose
