"""The fast path's inputs (`capsim.sensing.fastpath.surrogate`): the limb's geometry seen from fixed probe points
around the plate, and for the wet cloth the limb seen from the cloth's panels.

For one limb the arrays are tiny and each numpy call costs more than its arithmetic, so the
steps are arranged to need few calls, on contiguous arrays; the results do not depend on how
many limbs are computed together.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache, reduce

import numpy as np

from capsim.geometry import capsule_distance_grid
from capsim.sensing import layout
from capsim.sensing.meshing import graded_nodes

__all__ = ["CLOTH_RANGE", "cloth_features", "features", "probe_points"]


def probe_points() -> np.ndarray:
    """Probe points (P, 3), sensor frame: the plate plane, then three layers below it.

    The set is symmetric under x -> -x and y -> -y, so mirrored layouts map probes onto probes.
    """
    layers = [  # (depth, half-extent x, half-extent y, n_x, n_y)
        (0.0, 0.0575, 0.0425, 7, 5),
        (-0.025, 0.08, 0.06, 5, 3),
        (-0.07, 0.12, 0.09, 5, 3),
        (-0.15, 0.20, 0.15, 3, 3),
    ]
    points = []
    for z, hx, hy, nx, ny in layers:
        gx, gy = np.meshgrid(np.linspace(-hx, hx, nx), np.linspace(-hy, hy, ny), indexing="ij")
        points.append(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)]))
    return np.concatenate(points)


def features(capsules: np.ndarray, cloth: Mapping | None = None) -> np.ndarray:
    """Surrogate inputs (..., F): the limb's geometry seen from the probes.

    For every probe: the signed distance to the limb surface, log-scaled (cm); for the probes
    on the plate also the direction to the closest surface point and the radius of the
    capsule it lies on (local orientation and curvature). With `cloth` (a wet cloth's
    `capsim.sensing.fastpath.surrogate.fit_parameters`), also the limb seen from that cloth (`cloth_features`).
    """
    capsules = np.asarray(capsules, dtype=float)
    batch = capsules.shape[:-2]
    flat = capsules.reshape(math.prod(batch), *capsules.shape[-2:])  # (N, M, 7)
    if flat.shape[1] == 0:
        raise ValueError("a limb without capsules has no features (free space needs no surrogate)")
    mesh = None if cloth is None else _cloth_mesh_of(cloth)
    # With a cloth, the probes see its cover points too (`_cloth_features`).
    points, points_sq = (_PROBES, _PROBES_SQ) if mesh is None else (mesh.probes_and_cover, mesh.probes_and_cover_sq)
    out = np.empty((len(flat), _WIDTH + (0 if mesh is None else len(mesh.panels))))
    cover = np.empty((len(flat), len(points) - len(_PROBES)))
    step = _block(points, flat)
    for i in range(0, len(flat), step):
        cover[i:i + step] = _limb_features(flat[i:i + step], points, points_sq, out[i:i + step])
    if mesh is not None:
        _cloth_features(flat, cover, mesh, cloth, out[:, _WIDTH:])
    return out.reshape(*batch, out.shape[-1])


def _block(points: np.ndarray, capsules: np.ndarray) -> int:
    """Limbs (N, M, 7) per block of their distances to `points` (P, 3): ~2^16 distances (the
    working arrays stay in cache), in multiples of 32 limbs."""
    return 32 * max(1, 2**11 // (len(points) * max(1, capsules.shape[1])))


def _limb_features(capsules: np.ndarray, points: np.ndarray, points_sq: np.ndarray, out: np.ndarray) -> np.ndarray:
    """`features` of limbs (N, M, 7), less the cloth's, into `out` (N, F); `points` (P, 3) are
    the probes, then any others, whose signed distances to the limbs (N, others) it returns;
    `points_sq` their squared norms."""
    n = len(capsules)
    surface, t = capsule_distance_grid(points, capsules, points_sq)  # (M, N, P)
    # The nearest capsule (the first of equals) gives the signed distance, and on the plate
    # the direction and the radius (local orientation and curvature).
    sdf, nearest = _nearest(surface)
    nearest = nearest[:, :_N_PLATE].T  # (plate probes, N)
    limbs = np.arange(n)
    # (7, plate probes, N): `take` lays it out contiguously, and is faster than fancy indexing.
    closest = np.take(capsules.reshape(-1, 7).T, limbs * capsules.shape[1] + nearest, axis=1)
    along = t[nearest, limbs, _PLATE_INDEX]
    start = closest[:3]
    offset = _PLATE_PROBES_T - start - along * (closest[3:6] - start)  # (3, plate probes, N)
    norm = np.sqrt(np.add.reduce(offset * offset, axis=0))
    p, q = len(_PROBES), len(_PROBES) + 3 * _N_PLATE
    np.divide(offset, np.maximum(norm, 1e-12), out=out[:, p:q].reshape(n, _N_PLATE, 3).transpose(2, 1, 0))
    # On the plate the limb is never touched (sdf > 0) and the readings follow log(gap);
    # below it a probe may lie inside the limb, so a signed, log-like asinh. (Scaling before
    # the floor is the same: division by a positive constant keeps the order.)
    gap = sdf[:, :p] / 0.01
    np.log(np.maximum(gap[:, :_N_PLATE], 1e-4 / 0.01), out=out[:, :_N_PLATE])
    np.arcsinh(gap[:, _N_PLATE:], out=out[:, _N_PLATE:p])
    np.log(closest[6].T / 0.05, out=out[:, q:_WIDTH])
    return sdf[:, p:]


def _nearest(surface: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least of distances (M, N, P) over the capsules (N, P), and the first capsule giving it.

    For a few limbs numpy's reductions need the fewest calls; for many, arithmetic is faster than
    `argmin` (and `np.where`) along the capsules.
    """
    if surface.shape[1] <= 8:
        return np.minimum.reduce(surface, axis=0), surface.argmin(axis=0)
    least, nearest = surface[0], np.zeros(surface.shape[1:], dtype=np.intp)
    for k in range(1, len(surface)):
        nearest = np.maximum(nearest, (surface[k] < least) * k)  # the nearest so far is below k
        least = np.minimum(least, surface[k])
    return least, nearest


def cloth_features(capsules: np.ndarray, cloth: Mapping) -> np.ndarray:
    """The wet cloth of `cloth` (its `capsim.sensing.fastpath.surrogate.fit_parameters`) seen from the limbs
    (N, M, 7): per quad of its mesh, the skin's log distance from the cloth's mid-plane (cm, up
    to CLOTH_RANGE) and the fraction of its panels at the skin's potential, touching it or
    pressed onto it (N, 2 Q).

    The cloth sits under the plate, so near it the network follows the distance to the cloth
    rather than to the plate; and the reference switches a panel's contact on and off at a
    skin distance (`capsim.sensing.layout.cloth_contact`), a step that no smooth function of
    distances reproduces: the same rule applied here hands the step to the surrogate.
    """
    mesh = _cloth_mesh_of(cloth)
    out = np.empty((len(capsules), len(mesh.panels)))
    _cloth_features(capsules, _surface_distance(mesh.cover_points, capsules), mesh, cloth, out)
    return out


def _cloth_features(capsules: np.ndarray, cover: np.ndarray, mesh: _ClothMesh, cloth: Mapping,
                    out: np.ndarray) -> None:
    """`cloth_features` into `out` (N, 2 Q), given the limbs' signed distances to the mesh's
    cover points (N, 25)."""
    quads = len(mesh.panels) // 2
    # Far from the cloth: the skin held at CLOTH_RANGE, no contact.
    out[:, :quads] = np.log(CLOTH_RANGE / 0.01)
    out[:, quads:] = 0.0
    # The distance is 1-Lipschitz: a limb farther than CLOTH_RANGE + reach from every cover
    # point is farther than CLOTH_RANGE from every panel.
    near = np.flatnonzero(cover.min(axis=1) <= CLOTH_RANGE + mesh.reach)
    if len(near) == 0:
        return
    thickness = float(cloth["cloth_thickness"])
    skin_gap = _surface_distance(mesh.panels, capsules[near], mesh.panels_sq)  # (n, panels), quad by quad
    keep, contact = layout.cloth_contact(skin_gap, np.ones(skin_gap.shape[-1]), thickness,
                                         float(cloth["cloth_contact_conductance"]))
    distance = np.log(skin_gap.clip(0.05 * thickness, CLOTH_RANGE) / 0.01)
    states = np.concatenate([distance, (contact > 0) | ~keep], axis=-1)  # (n, 2 panels)
    out[near] = 0.5 * (states[:, 0::2] + states[:, 1::2])


CLOTH_RANGE = 0.04
"""Metres; farther, the cloth features hold the skin at this distance (the plate's probes see it)."""


def _surface_distance(points: np.ndarray, capsules: np.ndarray, points_sq: np.ndarray | None = None) -> np.ndarray:
    """Signed distance (N, P) from points (P, 3) to the union of each limb's capsules (N, M, 7)."""
    out = np.empty((len(capsules), len(points)))
    step = _block(points, capsules)
    for i in range(0, len(capsules), step):
        out[i:i + step] = reduce(np.minimum, capsule_distance_grid(points, capsules[i:i + step], points_sq)[0])
    return out


@dataclass(frozen=True)
class _ClothMesh:
    panels: np.ndarray
    """The panels' centroids (2 Q, 3), quad by quad of the cloth's mesh, two per quad."""
    cover_points: np.ndarray
    """A 5 x 5 grid over the cloth's mid-plane; every centroid lies within `reach` of one."""
    reach: float
    probes_and_cover: np.ndarray
    """The probes, then the cover points."""
    panels_sq: np.ndarray
    probes_and_cover_sq: np.ndarray
    """The squared norms of `panels` and `probes_and_cover`."""


def _cloth_mesh_of(cloth: Mapping) -> _ClothMesh:
    return _cloth_mesh(float(cloth["cloth_thickness"]), float(cloth["cloth_sheet_resistance"]),
                       tuple(cloth["cloth_divisions"]))


@lru_cache(maxsize=4)
def _cloth_mesh(thickness: float, sheet_resistance: float, divisions: tuple[int, int]) -> _ClothMesh:
    triangles, _ = layout.cloth_sheet(thickness, sheet_resistance, divisions)
    centroids = triangles.mean(axis=1)
    nx, ny = divisions
    # The sheet's nodes are graded towards its edges (`capsim.sensing.meshing.rectangle_sheet`).
    ix = np.searchsorted(layout.PLATE_SIZE[0] * (graded_nodes(nx) - 0.5), centroids[:, 0]) - 1
    iy = np.searchsorted(layout.PLATE_SIZE[1] * (graded_nodes(ny) - 0.5), centroids[:, 1]) - 1
    by_quad = np.argsort(ix * ny + iy, kind="stable")
    if not np.array_equal(np.bincount(ix * ny + iy, minlength=nx * ny), np.full(nx * ny, 2)):
        raise RuntimeError("the cloth mesh is not two triangles per quad")
    lo, hi = centroids.min(axis=0), centroids.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 5), np.linspace(lo[1], hi[1], 5), indexing="ij")
    cover = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, centroids[0, 2])])
    reach = np.linalg.norm(centroids[:, None] - cover[None], axis=-1).min(axis=1).max()
    panels, probes_and_cover = centroids[by_quad], np.concatenate([_PROBES, cover])
    return _ClothMesh(panels, cover, float(reach), probes_and_cover,
                      _squared_norms(panels), _squared_norms(probes_and_cover))


def _squared_norms(points: np.ndarray) -> np.ndarray:
    return (points**2).sum(axis=1)


_PROBES = probe_points()
_N_PLATE = int(np.count_nonzero(_PROBES[:, 2] == 0.0))  # the plate's probes come first
_WIDTH = len(_PROBES) + 4 * _N_PLATE
_PROBES_SQ = _squared_norms(_PROBES)
_PLATE_PROBES_T = _PROBES[:_N_PLATE].T[:, :, None]  # (3, plate probes, 1)
_PLATE_INDEX = np.arange(_N_PLATE)[:, None]
