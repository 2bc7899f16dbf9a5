"""The reference solve of the sensor: boundary-element assembly of electrodes, wet cloth and
limb (`capsim.sensing.electrostatics`), Richardson-extrapolated over the electrode mesh.

The limb's flat panels are shifted onto the capsules' mean surface (`capsim.sensing.meshing`): the
limb-induced increase then converges to 0.2-0.3 % at the default resolution instead of ~1 %.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from capsim import geometry
from capsim.constants import N_ELECTRODES
from capsim.sensing import electrostatics, layout, meshing
from capsim.sensing.circuit import Network

__all__ = ["reference_network"]


def reference_network(sensor: "capsim.sensing.sensor.Sensor", capsules: np.ndarray) -> Network:
    """Boundary-element solve of one pose (M, 7), sensor frame: the conductor network of
    electrodes, cloth and limb, for `sensor`'s cover and resolution."""
    capsules = sensor.effective_capsules(layout.check_capsules(capsules))
    res = sensor.resolution
    parts, owners = [], []
    n_nodes = N_ELECTRODES
    cloth_links = np.zeros((0, 3))
    cloth_contact = np.zeros(0)
    if sensor.cover == "wet_cloth":
        cloth, cloth_links, cloth_contact = _cloth_panels(sensor, capsules)
        parts.append(cloth)
        owners.append(np.arange(n_nodes, n_nodes + len(cloth)))
        n_nodes += len(cloth)
    if len(capsules):
        limb = meshing.limb_triangles(capsules, _plate_size_field(res))
        parts.append(limb)
        owners.append(np.full(len(limb), n_nodes))
        n_nodes += 1
    # Richardson extrapolation over the electrode mesh: the edge singularity makes the
    # error fall as 1/n^2 in the divisions n, so two solves remove its leading term.
    coarse, fine = res.electrode_divisions, round(1.5 * res.electrode_divisions)
    rest = np.concatenate(parts) if parts else np.zeros((0, 3, 3))
    rest_owner = np.concatenate(owners) if owners else np.zeros(0, dtype=int)
    rest_centroids = rest.mean(axis=1)
    rest_block = electrostatics.potential_matrix(rest_centroids, rest)
    solves = []
    for n in (coarse, fine):
        electrodes, electrode_owner, electrode_block = _electrode_block(n)
        centroids = electrodes.mean(axis=1)
        system = np.block([
            [electrode_block, electrostatics.potential_matrix(centroids, rest)],
            [electrostatics.potential_matrix(rest_centroids, electrodes), rest_block],
        ])
        triangles = np.concatenate([electrodes, rest])
        owner = np.concatenate([electrode_owner, rest_owner])
        charges = electrostatics.solve_charges(triangles, owner, n_nodes, system)
        solves.append(electrostatics.maxwell_from_charges(charges, owner, n_nodes))
    weight = coarse**2 / (fine**2 - coarse**2)
    maxwell = solves[1] + weight * (solves[1] - solves[0])
    return Network(sensor, maxwell, cloth_links, cloth_contact, has_limb=len(capsules) > 0)


def _cloth_panels(sensor: "capsim.sensing.sensor.Sensor", capsules: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cloth panels off the skin, their sheet links (i, j, siemens) and contact conductances."""
    triangles, links = sensor.cloth_sheet()
    skin_gap = (
        geometry.limb_distance(triangles.mean(axis=1), capsules) if len(capsules) else np.full(len(triangles), np.inf)
    )
    keep, contact = sensor.cloth_contact(skin_gap, electrostatics.triangle_areas(triangles))
    new_index = np.cumsum(keep) - 1
    both = keep[links[:, 0].astype(int)] & keep[links[:, 1].astype(int)]
    kept_links = links[both].copy()
    kept_links[:, :2] = new_index[kept_links[:, :2].astype(int)]
    return triangles[keep], kept_links, contact[keep]


@lru_cache(maxsize=8)
def _electrode_block(divisions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Electrode triangles, their owners and their self-interaction block (cached)."""
    electrodes = [np.asarray(m.vertices)[np.asarray(m.faces)] for m in layout.electrode_sheets(divisions)]
    triangles = np.concatenate(electrodes)
    owner = np.concatenate([np.full(len(e), k) for k, e in enumerate(electrodes)])
    return triangles, owner, electrostatics.potential_matrix(triangles.mean(axis=1), triangles)


def _plate_size_field(res: layout.Resolution):
    """Limb panel size growing with the distance to the sensor plate."""
    half = np.array(layout.PLATE_SIZE) / 2

    def size(points: np.ndarray) -> np.ndarray:
        outside = np.maximum(np.abs(points[:, :2]) - half, 0.0)
        dist = np.sqrt(np.sum(outside**2, axis=1) + points[:, 2] ** 2)
        return np.clip(res.limb_size_ratio * dist, res.limb_min_size, res.limb_max_size)

    return size
