"""The reference field solver against exact results."""

import numpy as np
import pytest
import trimesh

from capsim.sensing import electrostatics as es
from capsim.sensing import meshing

EPS0 = es.EPS0


def _brute_force(point: np.ndarray, tri: np.ndarray, n: int = 400) -> float:
    """Midpoint rule on a fine sub-grid of the triangle."""
    u, v = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    keep = u + v < 1
    pts = tri[0] + u[keep, None] * (tri[1] - tri[0]) + v[keep, None] * (tri[2] - tri[0])
    area = es.triangle_areas(tri[None])[0]
    return area * np.mean(1.0 / np.linalg.norm(pts - point, axis=1))


@pytest.mark.parametrize(
    "point",
    [[0.4, 0.3, 0.5], [2.0, 1.0, 0.1], [0.4, 0.3, 0.05], [-0.5, 0.0, 0.0], [2.0, 0.0, 0.0], [0.3, 0.2, -0.2]],
)
def test_triangle_potential_matches_quadrature(point):
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.3, 0.8, 0.0]])
    exact = es.triangle_potential(np.array(point), tri)
    assert exact == pytest.approx(_brute_force(np.array(point), tri), rel=2e-3)


def test_triangle_potential_at_centroid_of_equilateral_triangle():
    # At the centroid of an equilateral triangle of side a each edge contributes
    # r_in * ln((R + a/2) / (R - a/2)) with r_in = a / (2 sqrt 3), R = a / sqrt 3: sqrt(3) a ln(2 + sqrt 3).
    a = 0.01
    tri = np.array([[0.0, 0.0, 0.0], [a, 0.0, 0.0], [a / 2, a * np.sqrt(3) / 2, 0.0]])
    value = es.triangle_potential(tri.mean(axis=0), tri)
    assert value == pytest.approx(np.sqrt(3) * a * np.log(2 + np.sqrt(3)), rel=1e-12)


def test_isolated_sphere_within_0p2_percent():
    c = es.capacitance_matrix([meshing.sphere(0.05, 4)])
    assert c.shape == (1, 1)
    assert c[0, 0] == pytest.approx(4 * np.pi * EPS0 * 0.05, rel=2e-3)


def test_sphere_error_falls_under_refinement():
    exact = 4 * np.pi * EPS0
    errors = [abs(es.capacitance_matrix([meshing.sphere(1.0, s)])[0, 0] / exact - 1) for s in (1, 2, 3)]
    assert errors[0] > errors[1] > errors[2]


def test_thin_disk_within_0p5_percent():
    c = es.capacitance_matrix([meshing.disk_sheet(0.02, 10)])
    assert c[0, 0] == pytest.approx(8 * EPS0 * 0.02, rel=5e-3)


def test_coaxial_disks_at_gap_equal_radius_within_0p5_percent():
    a = 0.02
    lower, upper = meshing.disk_sheet(a, 10), meshing.disk_sheet(a, 10)
    upper.apply_translation([0.0, 0.0, a])
    c = es.capacitance_matrix([lower, upper])
    # Held at +V/2 and -V/2: Q = (C11 - C12) V / 2 on the positive disk.
    assert (c[0, 0] - c[0, 1]) / 2 / (EPS0 * a) == pytest.approx(7.28313993, rel=5e-3)


def test_maxwell_matrix_symmetry_signs_and_far_field():
    r, d = 0.01, 0.2
    s1, s2 = meshing.sphere(r, 3), meshing.sphere(r, 3)
    s2.apply_translation([d, 0.0, 0.0])
    c = es.capacitance_matrix([s1, s2])
    assert np.allclose(c, c.T)
    assert np.all(np.diag(c) > 0) and c[0, 1] < 0
    # Two small spheres far apart: C12 = -(4 pi eps0)^-1 C1 C2 / d to first order in r/d.
    c_self = 4 * np.pi * EPS0 * r
    assert c[0, 1] == pytest.approx(-c_self**2 / (4 * np.pi * EPS0 * d), rel=0.02)
    # Rows sum to the capacitance to infinity, which is positive.
    assert np.all(c.sum(axis=1) > 0)


def test_open_sheet_and_closed_solid_mix():
    plate = meshing.rectangle_sheet(np.array([0.0, 0.0, 0.0]), 0.03, 0.03, 6, 6)
    ball = meshing.sphere(0.01, 2)
    ball.apply_translation([0.0, 0.0, -0.03])
    c = es.capacitance_matrix([plate, ball])
    alone = es.capacitance_matrix([plate])
    assert c[0, 0] > alone[0, 0]  # a grounded neighbour raises the self capacitance
    assert c[0, 1] < 0


def test_bad_meshes_raise():
    with pytest.raises(ValueError, match="at least one"):
        es.capacitance_matrix([])
    bad = meshing.sphere(1.0, 1)
    bad.vertices[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        es.capacitance_matrix([bad])
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="degenerate"):
        es.capacitance_matrix([flat])
