"""Surface meshes for the field solver: graded sheets (edge singularities) and adaptive capsules.

Sheets are graded towards their rims, where the charge density of a thin conductor grows as
1/sqrt(distance to the edge). Capsules are refined where a caller-supplied size field asks
for small panels (near the sensor) and kept coarse elsewhere; refinement splits triangles
into four and projects the new vertices onto the exact capsule surface. A flat panel
inscribed in the curved surface lies inside it by the chord sag (about h^2 / 8R for edge h),
which makes the limb look farther away and converges slowly; each capsule panel is therefore
shifted along its normal until its mean distance to the surface is zero. Piecewise-constant
collocation does not need conforming meshes, so hanging vertices and the resulting small
gaps between panels are harmless.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from capsim.geometry import capsule_distance
from capsim.sensing.electrostatics import GAUSS_BARY

SizeField = Callable[[np.ndarray], np.ndarray]
"""Maps points (N, 3) to the largest panel edge length wanted there (N,), metres."""


def graded_nodes(n: int) -> np.ndarray:
    """n + 1 nodes on [0, 1], Chebyshev-graded (dense at both ends)."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n + 1) / n))


def rectangle_sheet(center: np.ndarray, size_x: float, size_y: float, n_x: int, n_y: int) -> trimesh.Trimesh:
    """Open rectangular sheet in the plane z = center[2], graded towards its edges, normal +z.

    Each quad is split along the diagonal that points away from the centre, so the mesh is
    mirror symmetric about both centre lines when n_x and n_y are even.
    """
    xs = center[0] + size_x * (graded_nodes(n_x) - 0.5)
    ys = center[1] + size_y * (graded_nodes(n_y) - 0.5)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, center[2])])
    index = np.arange(gx.size).reshape(gx.shape)
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    cell_x, cell_y = np.meshgrid(np.arange(n_x) - (n_x - 1) / 2, np.arange(n_y) - (n_y - 1) / 2, indexing="ij")
    along_ac = (cell_x * cell_y).ravel() >= 0  # diagonal a-c runs from (-, -) to (+, +)
    faces = np.concatenate([
        np.column_stack([a, b, c])[along_ac], np.column_stack([a, c, d])[along_ac],
        np.column_stack([a, b, d])[~along_ac], np.column_stack([b, c, d])[~along_ac],
    ])
    return trimesh.Trimesh(vertices, faces, process=False)


def disk_sheet(radius: float, n_rings: int) -> trimesh.Trimesh:
    """Open disk of the given radius in the plane z = 0, rings graded towards the rim."""
    radii = radius * np.sin(0.5 * np.pi * np.arange(n_rings + 1) / n_rings)
    vertices = [np.zeros((1, 3))]
    rings = [np.array([0])]
    start = 1
    for k in range(1, n_rings + 1):
        spacing = radii[k] - radii[k - 1]
        count = max(6, int(np.ceil(2 * np.pi * radii[k] / spacing / 1.5)))
        angle = np.arange(count) * 2 * np.pi / count + (0.5 * np.pi / count) * (k % 2)
        vertices.append(np.column_stack([radii[k] * np.cos(angle), radii[k] * np.sin(angle), np.zeros(count)]))
        rings.append(np.arange(start, start + count))
        start += count
    vertices = np.concatenate(vertices)
    faces = []
    for inner, outer in zip(rings[:-1], rings[1:]):
        faces.extend(_stitch_rings(vertices, inner, outer))
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def _stitch_rings(vertices: np.ndarray, inner: np.ndarray, outer: np.ndarray) -> list[list[int]]:
    """Triangulate the band between two concentric rings by merging them in angle order."""
    def angles(ring: np.ndarray) -> np.ndarray:
        return np.mod(np.arctan2(vertices[ring, 1], vertices[ring, 0]), 2 * np.pi)

    if len(inner) == 1:
        return [[inner[0], outer[i], outer[(i + 1) % len(outer)]] for i in range(len(outer))]
    a_in, a_out = angles(inner), angles(outer)
    inner, a_in = inner[np.argsort(a_in)], np.sort(a_in)
    outer, a_out = outer[np.argsort(a_out)], np.sort(a_out)
    faces, i, j = [], 0, 0
    n_in, n_out = len(inner), len(outer)
    while i < n_in or j < n_out:
        next_in = a_in[(i + 1) % n_in] + 2 * np.pi * ((i + 1) // n_in)
        next_out = a_out[(j + 1) % n_out] + 2 * np.pi * ((j + 1) // n_out)
        if j >= n_out or (i < n_in and next_in < next_out):
            faces.append([inner[i % n_in], outer[j % n_out], inner[(i + 1) % n_in]])
            i += 1
        else:
            faces.append([inner[i % n_in], outer[j % n_out], outer[(j + 1) % n_out]])
            j += 1
    return faces


def sphere(radius: float, subdivisions: int) -> trimesh.Trimesh:
    """Icosphere of the given radius centred at the origin."""
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)


def closest_on_segments(points: np.ndarray, capsules: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest axis points (N, M, 3) and signed surface distances (N, M) of points (N, 3) to
    capsules (M, 7) (`capsim.geometry.capsule_distance`)."""
    t, distance = capsule_distance(points[:, None, :], capsules[None])
    return capsules[None, :, :3] + t[..., None] * (capsules[None, :, 3:6] - capsules[None, :, :3]), distance


def capsule_sdf(points: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """Signed distance (N,) from points (N, 3) to the union of capsules (M, 7)."""
    return closest_on_segments(points, capsules)[1].min(axis=1)


def _project(points: np.ndarray, capsule: np.ndarray) -> np.ndarray:
    foot, _ = closest_on_segments(points, capsule[None])
    offset = points - foot[:, 0]
    norm = np.linalg.norm(offset, axis=-1, keepdims=True)
    return foot[:, 0] + capsule[6] * offset / np.maximum(norm, 1e-300)


def capsule_triangles(capsule: np.ndarray, size_field: SizeField, max_levels: int = 8) -> np.ndarray:
    """Triangle soup (T, 3, 3) on one capsule's surface, refined until edges meet the size field."""
    triangles = _capsule_base(capsule)
    done = []
    for _ in range(max_levels):
        edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=-1).max(axis=1)
        split = edges > size_field(triangles.mean(axis=1))
        done.append(triangles[~split])
        if not split.any():
            triangles = triangles[:0]
            break
        triangles = _subdivide(triangles[split], capsule)
    done.append(triangles)
    return _onto_mean_surface(np.concatenate(done), capsule)


def _onto_mean_surface(triangles: np.ndarray, capsule: np.ndarray) -> np.ndarray:
    """Shift each inscribed panel outwards along its normal by its mean sag below the surface.

    The mean is taken at the three Strang-Fix points, exact for the quadratic sag.
    """
    points = np.einsum("qk,tkd->tqd", GAUSS_BARY, triangles).reshape(-1, 3)
    sag = closest_on_segments(points, capsule[None])[1].reshape(-1, 3).mean(axis=1)
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    centroids = triangles.mean(axis=1)
    foot, _ = closest_on_segments(centroids, capsule[None])
    normal *= np.sign(np.einsum("td,td->t", normal, centroids - foot[:, 0]))[:, None]
    return triangles - sag[:, None, None] * normal[:, None, :]


def _capsule_base(capsule: np.ndarray, n_around: int = 16) -> np.ndarray:
    """Coarse capsule surface with near-isotropic triangles: rings of n_around vertices."""
    p0, p1, radius = capsule[:3], capsule[3:6], float(capsule[6])
    length = float(np.linalg.norm(p1 - p0))
    axis = (p1 - p0) / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    across = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, across)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    n_cap = n_around // 4
    n_axial = max(1, int(np.ceil(length / (2 * np.pi * radius / n_around))))
    polar = np.pi / 2 * np.arange(1, n_cap + 1) / n_cap  # from the pole to the equator
    # Rings as (axial position, ring radius), from the p0 pole to the p1 pole.
    rings = [(-radius * np.cos(a), radius * np.sin(a)) for a in polar]
    rings += [(length * k / n_axial, radius) for k in range(1, n_axial + 1)]
    rings += [(length + radius * np.cos(a), radius * np.sin(a)) for a in polar[::-1][1:]]
    angle = 2 * np.pi * np.arange(n_around) / n_around
    ring_points = [
        p0 + s * axis + r * (np.cos(angle + 0.5 * (k % 2) * (2 * np.pi / n_around))[:, None] * u
                             + np.sin(angle + 0.5 * (k % 2) * (2 * np.pi / n_around))[:, None] * v)
        for k, (s, r) in enumerate(rings)
    ]
    south, north = p0 - radius * axis, p1 + radius * axis
    tris = []
    nxt = np.roll(np.arange(n_around), -1)
    tris.append(np.stack([np.broadcast_to(south, (n_around, 3)), ring_points[0][nxt], ring_points[0]], axis=1))
    for k in range(len(ring_points) - 1):
        a, b = ring_points[k], ring_points[k + 1]
        if k % 2 == 0:
            tris.append(np.stack([a, a[nxt], b], axis=1))
            tris.append(np.stack([a[nxt], b[nxt], b], axis=1))
        else:
            tris.append(np.stack([a, b[nxt], b], axis=1))
            tris.append(np.stack([a, a[nxt], b[nxt]], axis=1))
    last = ring_points[-1]
    tris.append(np.stack([last, last[nxt], np.broadcast_to(north, (n_around, 3))], axis=1))
    return _project(np.concatenate(tris).reshape(-1, 3), capsule).reshape(-1, 3, 3)


def _subdivide(triangles: np.ndarray, capsule: np.ndarray) -> np.ndarray:
    """Split each triangle into four, projecting edge midpoints onto the capsule surface."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    mids = np.stack([(a + b) / 2, (b + c) / 2, (c + a) / 2], axis=1)
    ab, bc, ca = _project(mids.reshape(-1, 3), capsule).reshape(-1, 3, 3).transpose(1, 0, 2)
    return np.concatenate(
        [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
    )


def limb_triangles(capsules: np.ndarray, size_field: SizeField) -> np.ndarray:
    """Triangle soup of the surface of a union of capsules (one conductor).

    Panels whose centroid lies inside another capsule of the union are dropped: they are
    interior to the conductor and carry no charge.
    """
    parts = []
    for k, capsule in enumerate(capsules):
        tri = capsule_triangles(capsule, size_field)
        others = np.delete(capsules, k, axis=0)
        if len(others):
            inside = capsule_sdf(tri.mean(axis=1), others) < -1e-6 * capsule[6]
            tri = tri[~inside]
        parts.append(tri)
    return np.concatenate(parts)
