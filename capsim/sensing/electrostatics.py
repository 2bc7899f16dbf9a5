"""Reference electrostatic field solver: boundary elements for perfect conductors in free space.

Method of moments with piecewise-constant surface charge on flat triangles and collocation at
the triangle centroids. The potential of a uniformly charged triangle is integrated
analytically for nearby observation points (the closed form of Wilton et al. 1984 / Graglia
1993, written in a cancellation-free way), with a 3-point Gauss rule at intermediate
distances and the centroid (point charge) beyond. Conductors may be closed surfaces or open
sheets; an open sheet carries the sum of the charge on its two faces, which is what a single
layer represents. Potential is zero at infinity.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg
import trimesh

EPS0 = 8.8541878128e-12
"""Vacuum permittivity, F/m."""

NEAR_RATIO = 2.5
"""Pairs closer than this many source-panel sizes are integrated analytically."""
MID_RATIO = 5.0
"""Pairs closer than this (and not near) use a 3-point Gauss rule; farther ones the centroid."""

# Strang-Fix degree-2 rule on the triangle: barycentric points (interior) and weights.
GAUSS_BARY = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
_GAUSS_W = np.full(3, 1 / 3)
_CHUNK = 1 << 20


def triangle_potential(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Exact integral of 1/|r - r'| over flat triangles, pairwise.

    points (..., 3) and triangles (..., 3, 3) broadcast against each other; returns (...)
    in metres (the potential of unit surface charge density is this times 1/(4 pi eps0)).
    """
    r = np.asarray(points, dtype=float)
    tri = np.asarray(triangles, dtype=float)
    v0, v1, v2 = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    normal = np.cross(v1 - v0, v2 - v0)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    height = np.einsum("...i,...i->...", r - v0, normal)
    abs_h = np.abs(height)
    foot = r - height[..., None] * normal
    total = np.zeros(np.broadcast_shapes(r.shape[:-1], tri.shape[:-2]))
    for a, b in ((v0, v1), (v1, v2), (v2, v0)):
        edge = b - a
        edge_len = np.linalg.norm(edge, axis=-1, keepdims=True)
        along = edge / edge_len
        outward = np.cross(along, normal)
        l_plus = np.einsum("...i,...i->...", b - foot, along)
        l_minus = np.einsum("...i,...i->...", a - foot, along)
        p0 = np.einsum("...i,...i->...", a - foot, outward)
        r0_sq = p0 * p0 + height * height
        r_plus = np.linalg.norm(r - b, axis=-1)
        r_minus = np.linalg.norm(r - a, axis=-1)
        log_term = np.log(_r_plus_l(r_plus, l_plus, r0_sq) / _r_plus_l(r_minus, l_minus, r0_sq))
        log_term = np.where(np.abs(p0) > 1e-14 * edge_len[..., 0], p0 * log_term, 0.0)
        atan_term = np.arctan2(p0 * l_plus, r0_sq + abs_h * r_plus) - np.arctan2(
            p0 * l_minus, r0_sq + abs_h * r_minus
        )
        total += log_term - abs_h * atan_term
    return total


def _r_plus_l(r: np.ndarray, l: np.ndarray, r0_sq: np.ndarray) -> np.ndarray:
    """R + l without cancellation when l is negative (R + l = R0^2 / (R - l))."""
    safe = np.where(l >= 0, r + l, r0_sq / np.maximum(r - l, 1e-300))
    return np.maximum(safe, 1e-300)


def potential_matrix(targets: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Matrix G (P, T) with G[p, t] = integral of 1/|x_p - y| over triangle t (metres).

    Analytic near the source panel, 3-point Gauss at intermediate distance, centroid far away.
    """
    targets = np.asarray(targets, dtype=float)
    triangles = np.asarray(triangles, dtype=float)
    centroids = triangles.mean(axis=1)
    areas = triangle_areas(triangles)
    dist_sq = targets @ centroids.T
    dist_sq *= -2.0
    dist_sq += np.einsum("pd,pd->p", targets, targets)[:, None]
    dist_sq += np.einsum("td,td->t", centroids, centroids)[None, :]
    np.maximum(dist_sq, 0.0, out=dist_sq)
    with np.errstate(divide="ignore"):
        result = areas[None, :] / np.sqrt(dist_sq)
    ratio = dist_sq
    ratio /= (2.0 * areas)[None, :]  # squared distance over squared panel size
    near = np.nonzero(ratio < NEAR_RATIO**2)
    result[near] = triangle_potential(targets[near[0]], triangles[near[1]])
    mid = np.nonzero((ratio >= NEAR_RATIO**2) & (ratio < MID_RATIO**2))
    quad_points = np.einsum("qk,tkd->tqd", GAUSS_BARY, triangles)
    for start in range(0, mid[0].size, _CHUNK):
        rows, cols = mid[0][start:start + _CHUNK], mid[1][start:start + _CHUNK]
        offset = quad_points[cols] - targets[rows][:, None, :]
        inv = 1.0 / np.sqrt(np.einsum("tqd,tqd->tq", offset, offset))
        result[rows, cols] = areas[cols] * (inv @ _GAUSS_W)
    return result


def triangle_areas(triangles: np.ndarray) -> np.ndarray:
    """Areas (T,) of triangles (T, 3, 3)."""
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    return 0.5 * np.linalg.norm(cross, axis=-1)


def solve_charges(triangles: np.ndarray, owner: np.ndarray, n_conductors: int, system: np.ndarray | None = None) -> np.ndarray:
    """Panel charges (T, K) in coulombs when conductor k is held at 1 V and all others at 0 V.

    `system` is the collocation matrix `potential_matrix(centroids, triangles)` if the caller
    already has it (e.g. assembled from cached blocks).
    """
    if system is None:
        system = potential_matrix(triangles.mean(axis=1), triangles)
    rhs = (owner[:, None] == np.arange(n_conductors)[None, :]).astype(float)
    density = _mixed_precision_solve(system, rhs)
    return 4.0 * np.pi * EPS0 * density * triangle_areas(triangles)[:, None]


def _mixed_precision_solve(system: np.ndarray, rhs: np.ndarray, steps: int = 3) -> np.ndarray:
    """Solve with a single-precision LU refined against the double-precision residual."""
    lu = scipy.linalg.lu_factor(system.astype(np.float32), check_finite=False)
    solution = scipy.linalg.lu_solve(lu, rhs.astype(np.float32)).astype(float)
    for _ in range(steps):
        residual = rhs - system @ solution
        solution += scipy.linalg.lu_solve(lu, residual.astype(np.float32)).astype(float)
    return solution


def maxwell_from_charges(charges: np.ndarray, owner: np.ndarray, n_conductors: int) -> np.ndarray:
    """Sum panel charges per conductor and symmetrise: the Maxwell matrix (K, K) in farads."""
    matrix = np.zeros((n_conductors, n_conductors))
    np.add.at(matrix, owner, charges)
    return 0.5 * (matrix + matrix.T)


def soup(meshes: Sequence[trimesh.Trimesh]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate meshes into a triangle soup (T, 3, 3) and the owning conductor of each (T,)."""
    if len(meshes) == 0:
        raise ValueError("capacitance_matrix needs at least one conductor mesh")
    triangles, owner = [], []
    for k, mesh in enumerate(meshes):
        tri = np.asarray(mesh.vertices, dtype=float)[np.asarray(mesh.faces)]
        if tri.size == 0:
            raise ValueError(f"conductor {k} has no triangles")
        if not np.all(np.isfinite(tri)):
            raise ValueError(f"conductor {k} has non-finite vertex coordinates")
        areas = triangle_areas(tri)
        if np.any(areas <= 1e-12 * areas.max()):
            raise ValueError(f"conductor {k} has degenerate (zero-area) triangles")
        triangles.append(tri)
        owner.append(np.full(len(tri), k))
    return np.concatenate(triangles), np.concatenate(owner)


def capacitance_matrix(meshes: Sequence[trimesh.Trimesh]) -> np.ndarray:
    """Maxwell capacitance matrix (K, K), farads, of K perfect conductors in free space.

    Each mesh is one conductor (closed surface or open sheet), in metres. C[i, i] > 0 is the
    charge on conductor i at 1 V with all others at 0 V; C[i, j] <= 0 the charge induced on j.
    Accuracy is set by the meshes: refine them (e.g. `refine`) to converge.
    """
    triangles, owner = soup(meshes)
    return maxwell_from_charges(solve_charges(triangles, owner, len(meshes)), owner, len(meshes))
