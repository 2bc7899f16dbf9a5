"""Surface meshes of the field solver: symmetry of the sheets, panels on the capsule surface."""

import numpy as np
import pytest

from capsim.sensing import meshing


def _canonical(triangles: np.ndarray) -> list:
    """Triangles as sorted vertex tuples, so that two soups compare as sets."""
    return sorted(tuple(sorted(map(tuple, np.round(t, 12)))) for t in triangles)


@pytest.mark.parametrize("n_x, n_y", [(8, 8), (12, 10)])
def test_rectangle_sheet_is_mirror_symmetric_with_upward_normals(n_x, n_y):
    sheet = meshing.rectangle_sheet(np.array([0.0, 0.0, 0.0]), 0.115, 0.085, n_x, n_y)
    triangles = np.asarray(sheet.vertices)[np.asarray(sheet.faces)]
    assert len(triangles) == 2 * n_x * n_y
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    assert np.all(normals[:, 2] > 0)
    assert sheet.area == pytest.approx(0.115 * 0.085, rel=1e-12)
    for axis in (0, 1):
        mirrored = triangles.copy()
        mirrored[..., axis] *= -1
        assert _canonical(mirrored) == _canonical(triangles)


def test_capsule_panels_lie_on_the_surface_on_average():
    capsule = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.04])
    triangles = meshing.capsule_triangles(capsule, lambda p: np.full(len(p), 0.02))
    bary = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
    points = np.einsum("qk,tkd->tqd", bary, triangles).reshape(-1, 3)
    distance = meshing.capsule_sdf(points, capsule[None]).reshape(-1, 3).mean(axis=1)
    vertices = meshing.capsule_sdf(triangles.reshape(-1, 3), capsule[None])
    # Inscribed panels would sit ~h^2 / 8R = 1.2 mm inside; shifted, their mean is on the surface
    # and their corners stand out by about the same amount.
    assert np.max(np.abs(distance)) < 2e-5
    assert vertices.min() > -1e-9 and vertices.max() > 2e-4
    # The shifted panels still cover the capsule's area to within the sag's order.
    area = np.sum(0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1))
    exact = 2 * np.pi * 0.04 * 0.2 + 4 * np.pi * 0.04**2
    assert area == pytest.approx(exact, rel=0.02)
