"""The fast path outside its fitted region: free space far away, a clear error on nonsense."""

import numpy as np
import pytest

from capsim.sensing.fastpath import surrogate as fastpath
from capsim.sensing.sensor import Sensor

COUNTS_PER_FARAD = 5e13


def _limb(distance, radius=0.04, direction=(0.0, 0.0, -1.0)):
    """A straight forearm-sized capsule whose surface is `distance` from the sensor origin."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    centre = (distance + radius) * d
    axis = np.cross(d, [0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    axis = 0.25 * axis / np.linalg.norm(axis)
    return np.array([[*(centre - axis), *(centre + axis), radius]])


@pytest.mark.parametrize("cover", ["gown", "wet_cloth", "none"])
def test_a_limb_far_away_reads_free_space(cover):
    sensor = Sensor(cover=cover)
    free = sensor.capacitance(np.zeros((0, 7)))
    far = np.stack([_limb(d, direction=v) for d in (10.0, 100.0, 1000.0) for v in ((0, 0, -1), (1, 1, 0), (0, 0, 1))])
    change = (sensor.capacitance(far) - free) * COUNTS_PER_FARAD
    assert np.abs(change).max() < 0.01


def test_inside_the_fitted_range_nothing_changes_and_the_change_decays_outside():
    sensor = Sensor(cover="none")
    near = np.stack([_limb(d) for d in (0.02, 0.1, 0.19)])
    moved, scale = fastpath.far_field(near)
    np.testing.assert_array_equal(moved, near)
    np.testing.assert_array_equal(scale, 1.0)
    free = sensor.capacitance(np.zeros((0, 7)))
    distances = [0.1, 0.2, 0.3, 0.5, 1.0, 3.0]
    change = (sensor.capacitance(np.stack([_limb(d) for d in distances])) - free).max(axis=1) * COUNTS_PER_FARAD
    assert np.all(np.diff(change) < 0) and np.all(change > 0)
    assert 0.1 < change[1] < 1.0  # at the edge of the fitted region, a fraction of a count


def test_far_field_moves_the_limb_to_the_edge():
    limb = _limb(5.0, direction=(1.0, 0.0, -1.0))
    moved, scale = fastpath.far_field(limb[None])
    start, axis = moved[0, 0, :3], moved[0, 0, 3:6] - moved[0, 0, :3]
    t = np.clip(-start @ axis / (axis @ axis), 0, 1)
    assert np.linalg.norm(start + t * axis) - moved[0, 0, 6] == pytest.approx(fastpath.FIT_RANGE)
    assert scale[0] == pytest.approx((fastpath.FIT_RANGE / 5.0) ** 2)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonsense_is_a_clear_error(bad):
    limb = _limb(0.05)
    limb[0, 2] = bad
    with pytest.raises(ValueError, match="finite"):
        Sensor(cover="none").capacitance(limb)
    with pytest.raises(ValueError, match="radii"):
        Sensor(cover="none").capacitance(_limb(0.05, radius=0.04) * [1, 1, 1, 1, 1, 1, -1])
