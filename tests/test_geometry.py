"""Shared geometry: rigid transforms and the label pose."""

import numpy as np

from capsim.geometry import label_pose, rigid_inverse


def test_rigid_inverse_undoes_the_transform():
    pose = label_pose(np.array([0.03, 0.05, 0.3, -0.2]))
    pose[:3, 3] += [0.4, -0.1, 0.9]
    np.testing.assert_allclose(rigid_inverse(pose) @ pose, np.eye(4), atol=1e-15)
    np.testing.assert_allclose(rigid_inverse(pose), np.linalg.inv(pose), atol=1e-15)


def test_label_pose_is_a_rotation_and_the_offset():
    pose = label_pose(np.array([0.02, 0.05, 0.1, 0.2]))
    rotation = pose[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(rotation), 1.0)
    np.testing.assert_array_equal(pose[:3, 3], [0.0, 0.02, 0.05])
