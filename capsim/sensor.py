"""The paper's six-electrode capacitive sensor: layout, covers, measurement modes.

Sensor frame: origin at the centre of the electrode face, the sensing face looks along -z,
x is the 3-electrode axis (the tool's X axis), y the 2-electrode axis. Electrodes are 3 cm
copper squares at x in {-42.5, 0, +42.5} mm and y in {+27.5, -27.5} mm on a 115 x 85 mm
polycarbonate plate, numbered row-major: index = 3 * row + column, row 0 at y = +27.5 mm,
columns with x ascending.

The limb is a perfect conductor (tissue relaxes in 30-200 ns, far faster than the
microsecond touch-sense cycle) tied to earth through the body's coupling capacitance.
Readings come from a nodal solve of the conductors' Maxwell matrix at the touch-sense
frequency, with the other electrodes either grounded ("grounded": C_ii) or floating on
their pin + trace stray capacitance ("floating": what touchRead sees; it includes the
measured pin's own stray capacitance).

Covers (``cover=``):
- ``"none"``: bare electrodes.
- ``"gown"``: a dry hospital-gown fabric layer lying on the limb, thickness ``gown_thickness``
  (0.4 mm: woven cotton/polyester gowns are 0.3-0.5 mm) and relative permittivity
  ``gown_permittivity`` (1.6: fibre-air mixtures of such fabrics measure 1.4-2.0). A layer of
  thickness t and permittivity eps_r crossed by the field along its normal is equivalent to a
  vacuum gap t / eps_r, so the fabric brings the limb's surface t (1 - 1 / eps_r) = 0.15 mm
  closer (thin-layer approximation, t << gap and t << limb radius). The gown is therefore
  nearly transparent: it changes the reading by under 1 % beyond 1.5 cm, which is why the
  paper could sense through it.
- ``"wet_cloth"``: a wet washcloth of thickness ``cloth_thickness`` (10 mm, folded) wrapped
  under the plate. Its water (conductivity 0.005-0.05 S/m) makes it a resistive sheet of
  ``cloth_sheet_resistance`` (3e4 ohm/sq) at its mid-plane, modelled panel by panel as an
  RC network: every cloth panel is a conductor node of the Maxwell matrix, neighbouring
  panels are joined by the sheet's conductance, and panels whose skin lies within the cloth's
  lower half are tied to the limb by ``cloth_contact_conductance`` (S/m^2, wet skin contact);
  cloth inside the limb is compressed onto the skin and becomes part of it. Off the skin the
  cloth floats, couples neighbouring electrodes and raises the baseline; on the skin it takes
  the body's potential. Readings are therefore substantially different from dry ones. The
  cloth nodes are eliminated exactly at the touch-sense frequency (`Network.reduced`), which
  leaves a complex network over the electrodes and the limb.

The limb's flat panels are shifted onto the capsules' mean surface (`capsim.meshing`): the
limb-induced increase then converges to 0.2-0.3 % at the default resolution instead of ~1 %.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
import trimesh

from capsim import electrostatics, meshing

ELECTRODE_SIZE = 0.03
PITCH_X = 0.0425
PITCH_Y = 0.055
PLATE_SIZE = (0.115, 0.085)
N_ELECTRODES = 6

Method = Literal["fast", "reference"]
Mode = Literal["grounded", "floating"]
Cover = Literal["none", "gown", "wet_cloth"]
COVERS = ("none", "gown", "wet_cloth")


def electrode_centers() -> np.ndarray:
    """Electrode centres (6, 3) in the sensor frame, row-major (row 0 at +y, x ascending)."""
    return np.array(
        [[(col - 1) * PITCH_X, (0.5 - row) * PITCH_Y, 0.0] for row in range(2) for col in range(3)]
    )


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


@dataclass(frozen=True)
class Sensor:
    """The six-electrode sensor with its cover, pin strays and the body's earth coupling."""

    cover: Cover = "none"
    stray_capacitance: tuple[float, ...] = (7.9e-12, 9.2e-12, 8.4e-12, 10.6e-12, 6.8e-12, 11.3e-12)
    """Pin + trace stray capacitance of each electrode, F (bare pins read 6-12 pF)."""
    body_ground_capacitance: float | None = 200e-12
    """Body-to-earth coupling, F (100-400 pF); None ties the limb to earth directly."""
    frequency: float = 0.5e6
    """Touch-sense excitation frequency, Hz."""
    gown_thickness: float = 0.4e-3
    gown_permittivity: float = 1.6
    cloth_thickness: float = 0.010
    cloth_sheet_resistance: float = 3.0e4
    """Ohm per square of the wet cloth."""
    cloth_contact_conductance: float = 2.0
    """S/m^2 through wet cloth onto skin (water 0.01 S/m across 5 mm)."""
    resolution: Resolution = field(default_factory=Resolution)

    def __post_init__(self) -> None:
        if self.cover not in COVERS:
            raise ValueError(f"unknown cover {self.cover!r}; expected one of {COVERS}")
        if len(self.stray_capacitance) != N_ELECTRODES or min(self.stray_capacitance) < 0:
            raise ValueError("stray_capacitance must be six non-negative values in farads")
        if self.body_ground_capacitance is not None and not self.body_ground_capacitance > 0:
            raise ValueError("body_ground_capacitance must be positive (farads) or None")

    def electrodes(self, divisions: int | None = None) -> list[trimesh.Trimesh]:
        """The six electrode sheets (sensor frame, metres), row-major."""
        n = divisions or self.resolution.electrode_divisions
        return [
            meshing.rectangle_sheet(c, ELECTRODE_SIZE, ELECTRODE_SIZE, n, n) for c in electrode_centers()
        ]

    def capacitance(
        self, capsules: np.ndarray, method: Method = "fast", mode: Mode = "floating"
    ) -> np.ndarray:
        """Per-electrode capacitance (..., 6), farads, with the limb given as capsules (..., M, 7).

        Capsules are [x0, y0, z0, x1, y1, z1, radius] in the sensor frame; M = 0 is free space.
        """
        capsules = validate_capsules(capsules)
        if mode not in ("grounded", "floating"):
            raise ValueError(f"unknown mode {mode!r}; expected 'grounded' or 'floating'")
        if method == "reference":
            flat = capsules.reshape(int(np.prod(capsules.shape[:-2])), *capsules.shape[-2:])
            out = np.array([self.reference_network(c).readings(mode) for c in flat])
            return out.reshape(*capsules.shape[:-2], N_ELECTRODES)
        if method == "fast":
            from capsim import fastpath

            return fastpath.capacitance(self, capsules, mode)
        raise ValueError(f"unknown method {method!r}; expected 'fast' or 'reference'")

    def effective_capsules(self, capsules: np.ndarray) -> np.ndarray:
        """The limb as the field sees it: the gown's equivalent gap makes it look thicker."""
        if self.cover != "gown":
            return capsules
        grown = capsules.copy()
        grown[..., 6] += self.gown_thickness * (1.0 - 1.0 / self.gown_permittivity)
        return grown

    def reference_network(self, capsules: np.ndarray) -> "Network":
        """Boundary-element solve of one pose: the conductor network of electrodes, cloth, limb."""
        capsules = self.effective_capsules(validate_capsules(capsules))
        res = self.resolution
        parts, owners = [], []
        n_nodes = N_ELECTRODES
        cloth_links = np.zeros((0, 3))
        cloth_contact = np.zeros(0)
        if self.cover == "wet_cloth":
            cloth, cloth_links, cloth_contact = self._cloth_panels(capsules)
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
            electrodes, electrode_owner, electrode_block = _electrode_block(self, n)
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
        return Network(self, maxwell, cloth_links, cloth_contact, has_limb=len(capsules) > 0)

    def _cloth_panels(self, capsules: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cloth panels off the skin, their sheet links (i, j, siemens) and contact conductances."""
        triangles, links = cloth_sheet(self)
        skin_gap = (
            meshing.capsule_sdf(triangles.mean(axis=1), capsules) if len(capsules) else np.full(len(triangles), np.inf)
        )
        keep, contact = self.cloth_contact(skin_gap, electrostatics.triangle_areas(triangles))
        new_index = np.cumsum(keep) - 1
        both = keep[links[:, 0].astype(int)] & keep[links[:, 1].astype(int)]
        kept_links = links[both].copy()
        kept_links[:, :2] = new_index[kept_links[:, :2].astype(int)]
        return triangles[keep], kept_links, contact[keep]

    def cloth_contact(self, skin_gap: np.ndarray, areas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which cloth panels stay off the skin, and each panel's conductance to it (siemens).

        A panel whose skin lies within the cloth's lower half touches it; one pressed (almost)
        onto the skin lies on it and becomes part of the limb.
        """
        keep = skin_gap > 0.05 * self.cloth_thickness
        touching = keep & (skin_gap < 0.5 * self.cloth_thickness)
        return keep, np.where(touching, self.cloth_contact_conductance * areas, 0.0)


@lru_cache(maxsize=8)
def cloth_sheet(sensor: Sensor) -> tuple[np.ndarray, np.ndarray]:
    """The cloth's panels (sensor frame) and the sheet conductance between neighbours.

    Panels sharing an edge are joined by sigma * edge length / centre distance (sigma = 1/R_s).
    """
    nx, ny = sensor.resolution.cloth_divisions
    sheet = meshing.rectangle_sheet(
        np.array([0.0, 0.0, -0.5 * sensor.cloth_thickness]), PLATE_SIZE[0], PLATE_SIZE[1], nx, ny
    )
    triangles = np.asarray(sheet.vertices)[np.asarray(sheet.faces)]
    centroids = triangles.mean(axis=1)
    edge_faces = _shared_edges(np.asarray(sheet.faces))
    i, j = edge_faces[:, 0], edge_faces[:, 1]
    edge_len = np.linalg.norm(sheet.vertices[edge_faces[:, 2]] - sheet.vertices[edge_faces[:, 3]], axis=-1)
    conductance = edge_len / np.linalg.norm(centroids[i] - centroids[j], axis=-1) / sensor.cloth_sheet_resistance
    return triangles, np.column_stack([i, j, conductance])


@lru_cache(maxsize=8)
def _electrode_block(sensor: Sensor, divisions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Electrode triangles, their owners and their self-interaction block (cached)."""
    electrodes = [np.asarray(m.vertices)[np.asarray(m.faces)] for m in sensor.electrodes(divisions)]
    triangles = np.concatenate(electrodes)
    owner = np.concatenate([np.full(len(e), k) for k, e in enumerate(electrodes)])
    return triangles, owner, electrostatics.potential_matrix(triangles.mean(axis=1), triangles)


def _shared_edges(faces: np.ndarray) -> np.ndarray:
    """Pairs of faces sharing an edge: rows (face_a, face_b, vertex_u, vertex_v)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    face_of = np.tile(np.arange(len(faces)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, face_of = edges[order], face_of[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    k = np.nonzero(same)[0]
    return np.column_stack([face_of[k], face_of[k + 1], edges[k, 0], edges[k, 1]])


def _plate_size_field(res: Resolution):
    """Limb panel size growing with the distance to the sensor plate."""
    half = np.array(PLATE_SIZE) / 2

    def size(points: np.ndarray) -> np.ndarray:
        outside = np.maximum(np.abs(points[:, :2]) - half, 0.0)
        dist = np.sqrt(np.sum(outside**2, axis=1) + points[:, 2] ** 2)
        return np.clip(res.limb_size_ratio * dist, res.limb_min_size, res.limb_max_size)

    return size


@dataclass
class Network:
    """Conductor nodes of one pose and the circuit around them.

    Nodes: 6 electrodes, then the wet cloth's panels (if any), then the limb (if present).
    """

    sensor: Sensor
    maxwell: np.ndarray
    cloth_links: np.ndarray
    cloth_contact: np.ndarray
    has_limb: bool

    def readings(self, mode: Mode) -> np.ndarray:
        """Capacitance each electrode reports (6,), farads, in the given measurement mode."""
        return measure(self.sensor, self.reduced(), self.has_limb, mode)

    def reduced(self) -> np.ndarray:
        """The network seen from the electrodes (and the limb): Y / (j omega), complex (K, K).

        Y is the nodal admittance at the touch-sense frequency: j omega times the Maxwell
        matrix plus the cloth's sheet and contact conductances. No current enters a cloth
        node from outside, so eliminating the cloth nodes (Kron reduction) is exact, and the
        pin strays and the body's earth coupling, which attach to the nodes kept, stay free.
        Without a cloth this is the Maxwell matrix itself.
        """
        n = len(self.maxwell)
        if n == N_ELECTRODES + self.has_limb:
            return self.maxwell
        omega = 2 * np.pi * self.sensor.frequency
        y = 1j * omega * self.maxwell.astype(complex)
        links = [(int(a) + N_ELECTRODES, int(b) + N_ELECTRODES, g) for a, b, g in self.cloth_links]
        links += [
            (N_ELECTRODES + k, n - 1, g) for k, g in enumerate(self.cloth_contact) if g > 0 and self.has_limb
        ]
        for a, b, g in links:
            y[[a, b], [a, b]] += g
            y[a, b] -= g
            y[b, a] -= g
        kept = np.r_[np.arange(N_ELECTRODES), [n - 1] if self.has_limb else []].astype(int)
        cloth = np.setdiff1d(np.arange(n), kept)
        y = y[np.ix_(kept, kept)] - y[np.ix_(kept, cloth)] @ np.linalg.solve(y[np.ix_(cloth, cloth)], y[np.ix_(cloth, kept)])
        return y / (1j * omega)


def measure(sensor: Sensor, network: np.ndarray, has_limb: bool, mode: Mode) -> np.ndarray:
    """What each electrode reports (..., 6), farads, for conductor networks (..., K, K).

    `network` is a Maxwell matrix or, with a wet cloth, the complex Y / (j omega) of
    `Network.reduced`; nodes: electrodes 0-5, then the limb (if `has_limb`). touchRead
    drives one electrode at a time; the others are grounded ("grounded") or float on their
    pin strays ("floating"); the limb floats on the body's earth coupling (or is earthed when
    that is None). The reading is the in-phase charge per volt, Im(I) / omega, at the
    touch-sense frequency; in floating mode it includes the driven pin's own stray capacitance.
    """
    k = network.shape[-1]
    omega = 2 * np.pi * sensor.frequency
    y = 1j * omega * network.astype(complex)
    nodes = list(range(k))
    if has_limb and sensor.body_ground_capacitance is None:
        nodes.remove(k - 1)  # an earthed limb is a fixed node at 0 V
    elif has_limb:
        y[..., k - 1, k - 1] += 1j * omega * sensor.body_ground_capacitance
    electrodes = np.arange(N_ELECTRODES)
    if mode == "floating":
        # Every pin carries its stray; with no current into the floating nodes, the driven
        # electrode's current is 1 / Z_ii of the impedance matrix Z = Y^-1 of all free nodes.
        y[..., electrodes, electrodes] += 1j * omega * np.array(sensor.stray_capacitance)
        z = np.linalg.inv(y[..., nodes, :][..., :, nodes])
        current = 1.0 / z[..., electrodes, electrodes]
    else:
        # Neighbours at 0 V: the electrodes' Schur complement over the free (limb) node.
        y = y[..., nodes, :][..., :, nodes]
        schur = y[..., :N_ELECTRODES, :N_ELECTRODES]
        if len(nodes) > N_ELECTRODES:
            free = slice(N_ELECTRODES, None)
            schur = schur - y[..., :N_ELECTRODES, free] @ np.linalg.solve(y[..., free, free], y[..., free, :N_ELECTRODES])
        current = schur[..., electrodes, electrodes]
    return current.imag / omega


def validate_capsules(capsules: np.ndarray) -> np.ndarray:
    """Check a capsule array (..., M, 7): finite, positive radii, clear of the electrode face."""
    capsules = np.asarray(capsules, dtype=float)
    if capsules.ndim < 2 or capsules.shape[-1] != 7:
        raise ValueError(f"capsules must have shape (..., M, 7), got {capsules.shape}")
    if not np.all(np.isfinite(capsules)):
        raise ValueError("capsules contain NaN or infinite values")
    if np.any(capsules[..., 6] <= 0):
        raise ValueError("capsule radii must be positive")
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
    half = np.array(PLATE_SIZE) / 2
    p0 = capsules[..., None, :3]
    d = capsules[..., None, 3:6] - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        breaks = np.concatenate(
            [(sign * half[k] - p0[..., k]) / d[..., k] for k in (0, 1) for sign in (-1.0, 1.0)], axis=-1
        )
    breaks = np.sort(np.clip(np.nan_to_num(breaks, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0), axis=-1)
    knots = np.concatenate([np.zeros_like(breaks[..., :1]), breaks, np.ones_like(breaks[..., :1])], axis=-1)
    lo, hi = knots[..., :-1], knots[..., 1:]
    mid = p0 + 0.5 * (lo + hi)[..., None] * d
    # On each piece the squared distance is sum_k (u_k + v_k t)^2 over the active coordinates.
    u, v = np.zeros(mid.shape), np.zeros(mid.shape)
    for k in (0, 1):
        side = np.sign(mid[..., k])
        active = np.abs(mid[..., k]) > half[k]
        u[..., k] = np.where(active, side * p0[..., k] - half[k], 0.0)
        v[..., k] = np.where(active, side * d[..., k], 0.0)
    u[..., 2], v[..., 2] = p0[..., 2], d[..., 2]
    vv = np.sum(v * v, axis=-1)
    vertex = np.clip(-np.sum(u * v, axis=-1) / np.where(vv > 0, vv, 1.0), lo, hi)
    candidates = np.concatenate([knots, vertex], axis=-1)
    point = p0 + candidates[..., None] * d
    outside = np.maximum(np.abs(point[..., :2]) - half, 0.0)
    dist = np.sqrt(np.sum(outside**2, axis=-1) + point[..., 2] ** 2)
    return dist.min(axis=-1) - capsules[..., 6]
