"""The sensor's physical layout: electrodes, plate, the wet cloth's sheet and its contact rule.

Sensor frame: origin at the centre of the electrode face, the sensing face looks along -z,
x is the 3-electrode axis (the tool's X axis), y the 2-electrode axis. Electrodes are 3 cm
copper squares at x in {-42.5, 0, +42.5} mm and y in {+27.5, -27.5} mm on a 115 x 85 mm
polycarbonate plate, numbered row-major: index = 3 * row + column, row 0 at y = +27.5 mm,
columns with x ascending. The covers are described in `capsim.sensing.sensor`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from capsim import geometry
from capsim.sensing import meshing

__all__ = [
    "ELECTRODE_SIZE", "PITCH_X", "PITCH_Y", "PLATE_SIZE", "Resolution",
    "check_capsules", "cloth_contact", "cloth_sheet", "electrode_centers", "electrode_sheets", "plate_clearance",
]

ELECTRODE_SIZE = 0.03
PITCH_X = 0.0425
PITCH_Y = 0.055
PLATE_SIZE = (0.115, 0.085)


def electrode_centers() -> np.ndarray:
    """Electrode centres (6, 3) in the sensor frame, row-major (row 0 at +y, x ascending)."""
    return np.array(
        [[(col - 1) * PITCH_X, (0.5 - row) * PITCH_Y, 0.0] for row in range(2) for col in range(3)]
    )


def electrode_sheets(divisions: int) -> list[trimesh.Trimesh]:
    """The six electrode sheets (sensor frame, metres), row-major, `divisions` graded per side."""
    return [meshing.rectangle_sheet(c, ELECTRODE_SIZE, ELECTRODE_SIZE, divisions, divisions) for c in electrode_centers()]


@dataclass(frozen=True)
class Resolution:
    """Mesh resolution of the reference solve (the convergence study picks the default)."""

    electrode_divisions: int = 8
    """Graded divisions per electrode side of the coarser of the two Richardson solves."""
    limb_size_ratio: float = 0.5
    """Limb panel edge / distance to the plate."""
    limb_min_size: float = 0.003
    """Smallest limb panel edge, m."""
    limb_max_size: float = 0.04
    """Largest limb panel edge, m."""
    cloth_divisions: tuple[int, int] = (12, 10)
    """Cloth sheet divisions along x and y (even: a mirror-symmetric mesh)."""

    def scaled(self, factor: float) -> "Resolution":
        """A finer (factor > 1) or coarser resolution."""
        return Resolution(
            electrode_divisions=max(2, round(self.electrode_divisions * factor)),
            limb_size_ratio=self.limb_size_ratio / factor,
            limb_min_size=self.limb_min_size / factor,
            limb_max_size=self.limb_max_size / factor,
            cloth_divisions=tuple(max(2, round(n * factor)) for n in self.cloth_divisions),
        )


@lru_cache(maxsize=8)
def cloth_sheet(thickness: float, sheet_resistance: float, divisions: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The wet cloth's panels (sensor frame), its mid-plane `thickness` / 2 under the plate, and
    the sheet conductance between neighbours: rows (i, j, siemens).

    Panels sharing an edge are joined by sigma * edge length / centre distance (sigma = 1/R_s).
    """
    nx, ny = divisions
    sheet = meshing.rectangle_sheet(np.array([0.0, 0.0, -0.5 * thickness]), PLATE_SIZE[0], PLATE_SIZE[1], nx, ny)
    triangles = np.asarray(sheet.vertices)[np.asarray(sheet.faces)]
    centroids = triangles.mean(axis=1)
    edge_faces = _shared_edges(np.asarray(sheet.faces))
    i, j = edge_faces[:, 0], edge_faces[:, 1]
    edge_len = np.linalg.norm(sheet.vertices[edge_faces[:, 2]] - sheet.vertices[edge_faces[:, 3]], axis=-1)
    conductance = edge_len / np.linalg.norm(centroids[i] - centroids[j], axis=-1) / sheet_resistance
    return triangles, np.column_stack([i, j, conductance])


def cloth_contact(
    skin_gap: np.ndarray, areas: np.ndarray, thickness: float, contact_conductance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which cloth panels stay off the skin, and each panel's conductance to it (siemens).

    A panel whose skin lies within the cloth's lower half touches it; one pressed (almost)
    onto the skin lies on it and becomes part of the limb.
    """
    keep = skin_gap > 0.05 * thickness
    touching = keep & (skin_gap < 0.5 * thickness)
    return keep, np.where(touching, contact_conductance * areas, 0.0)


def _shared_edges(faces: np.ndarray) -> np.ndarray:
    """Pairs of faces sharing an edge: rows (face_a, face_b, vertex_u, vertex_v)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    face_of = np.tile(np.arange(len(faces)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, face_of = edges[order], face_of[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    k = np.nonzero(same)[0]
    return np.column_stack([face_of[k], face_of[k + 1], edges[k, 0], edges[k, 1]])


def check_capsules(capsules: np.ndarray) -> np.ndarray:
    """Check a capsule array (..., M, 7) in the sensor frame (`capsim.geometry.check_capsules`)
    and that no capsule cuts through the electrode face."""
    capsules = geometry.check_capsules(capsules)
    # A capsule wholly below the plate's plane cannot touch it; only the others need the exact test.
    near = np.maximum(capsules[..., 2], capsules[..., 5]) + capsules[..., 6] >= 0
    if np.any(near) and np.any(plate_clearance(capsules[near]) <= 0):
        raise ValueError("a capsule cuts through the electrode face (z = 0 plane of the plate)")
    return capsules


def plate_clearance(capsules: np.ndarray) -> np.ndarray:
    """Signed distance from each capsule to the electrode plate rectangle (..., M).

    Along a capsule's axis p(t), the squared distance to the rectangle is convex and piecewise
    quadratic, with breaks where |x(t)| or |y(t)| crosses the plate's half size; the minimum
    is at an end, a break, or the vertex of one piece's quadratic, so all are tried.
    """
    p0 = capsules[..., None, :3]
    d = capsules[..., None, 3:6] - p0
    # Knots: the ends t = 0, 1 and, between them, the breaks (x or y at -half or +half).
    knots = np.empty((*capsules.shape[:-1], 6))
    knots[..., 0], knots[..., 5] = 0.0, 1.0
    breaks = knots[..., 1:5]
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(_PLATE_EDGES - p0[..., 0, [0, 0, 1, 1]], d[..., 0, [0, 0, 1, 1]], out=breaks)
    # An axis parallel to an edge divides by zero: fmax/fmin take nan to 0, +-inf to 1 or 0.
    np.fmin(np.fmax(breaks, 0.0, out=breaks), 1.0, out=breaks)
    breaks.sort(axis=-1)
    lo, hi = knots[..., :-1], knots[..., 1:]
    mid = p0 + 0.5 * (lo + hi)[..., None] * d
    # On each piece the squared distance is sum_k (u_k + v_k t)^2 over the active coordinates.
    u, v = np.empty(mid.shape), np.empty(mid.shape)
    side = np.sign(mid[..., :2])
    active = np.abs(mid[..., :2]) > _PLATE_HALF
    # (Products with the masks rather than np.where, which is slow on many capsules.)
    np.multiply(side * p0[..., :2] - _PLATE_HALF, active, out=u[..., :2])
    np.multiply(side * d[..., :2], active, out=v[..., :2])
    u[..., 2], v[..., 2] = p0[..., 2], d[..., 2]
    vv = (v * v).sum(axis=-1)
    vertex = np.minimum(np.maximum(-(u * v).sum(axis=-1) / (vv + (vv == 0)), lo), hi)  # vv = 0: a flat piece
    point = p0 + np.concatenate([knots, vertex], axis=-1)[..., None] * d
    outside = np.maximum(np.abs(point[..., :2]) - _PLATE_HALF, 0.0)
    outside *= outside
    dist = np.sqrt(outside[..., 0] + outside[..., 1] + point[..., 2] ** 2)
    return dist.min(axis=-1) - capsules[..., 6]


_PLATE_HALF = np.array(PLATE_SIZE) / 2
_PLATE_EDGES = np.array([-_PLATE_HALF[0], _PLATE_HALF[0], -_PLATE_HALF[1], _PLATE_HALF[1]])
"""x = -half, +half, then y = -half, +half."""
