"""The powder and the wipe rule: pressure and sliding remove a particle; either alone does not."""

import numpy as np
import pytest

from capsim.world import powder as powders
from capsim.world import scene, traversal, washcloth


@pytest.fixture(scope="module")
def bathing() -> scene.Scene:
    return scene.build_scene("training", "bathing_arm")


class FakeCloth(washcloth.Washcloth):
    """The scene's cloth with its pose, compression and pressure set by the test."""

    def __init__(self, model, pose: np.ndarray, pressure: float, compression: float = 0.002):
        super().__init__(model)
        self.pose, self.pressure, self.compression = pose.copy(), pressure, compression

    def frame(self, data):
        return self.pose[:3, 3].copy(), self.pose[:3, :3].copy()

    def compressions(self, data):
        return np.full(len(self.geoms), self.compression)

    def pressures(self, data):
        return np.full(len(self.geoms), self.pressure)


def _wipe(built: scene.Scene, pressure: float, step: float, ticks: int) -> powders.Powder:
    """Hold the cloth face on the forearm's top line at its middle and move it `step` (m) along the
    limb per tick, pressing with `pressure` (Pa) on every element."""
    powder = powders.Powder(built)
    capsules = built.limb_capsules_world()
    cloth = FakeCloth(built.model, np.eye(4), pressure)
    pose = traversal.surface_pose(capsules[1], 0.5, washcloth.THICKNESS - cloth.compression, -1.0)
    cloth.pose = pose
    powder._cloth = cloth
    for _ in range(ticks + 1):
        powder.update(built)
        cloth.pose[:3, 3] += step * pose[:3, 0]
    return powder


def _under_the_middle(built: scene.Scene, powder: powders.Powder) -> np.ndarray:
    """Particles on the forearm within 1 cm of its middle along the axis and on the top line."""
    capsules = built.limb_capsules_world()
    length = np.linalg.norm(capsules[1, 3:6] - capsules[1, :3])
    return (powder._index == 1) & (np.abs(powder._angle) < 1e-6) & (np.abs(powder._fraction - 0.5) * length < 0.01)


def test_the_visible_band_covers_the_forearm_and_upper_arm(bathing):
    powder = powders.Powder(bathing)
    assert len(powder) > 100 and powder.remaining == len(powder) and powder.fraction_removed == 0.0
    assert set(np.unique(powder._index)) == {0, 1}
    arc = np.abs(powder._angle) * bathing.limb_capsules_world()[powder._index, 6]
    assert arc.max() == pytest.approx(powders.BAND_HALF_WIDTH)


def test_pressure_and_sliding_wipe_a_particle(bathing):
    powder = _wipe(bathing, pressure=1.5 * powders.MIN_PRESSURE, step=0.01, ticks=3)
    middle = _under_the_middle(bathing, powder)
    assert middle.sum() >= 1
    assert np.all(powder.wiped[middle])
    assert 0.0 < powder.fraction_removed < 1.0
    assert powder.remaining == len(powder) - powder.wiped.sum()


def test_too_little_pressure_keeps_the_powder(bathing):
    powder = _wipe(bathing, pressure=0.5 * powders.MIN_PRESSURE, step=0.01, ticks=3)
    assert powder.remaining == len(powder)
    # The history knows what a lower threshold would have done.
    middle = _under_the_middle(bathing, powder)
    assert powder.fraction_removed_at(0.4 * powders.MIN_PRESSURE) >= middle.sum() / len(powder)
    assert powder.fraction_removed_at(powders.MIN_PRESSURE) == 0.0


def test_a_narrower_band_counts_only_its_own_particles(bathing):
    powder = _wipe(bathing, pressure=1.5 * powders.MIN_PRESSURE, step=0.01, ticks=3)
    centre = powder.arc <= powders.CENTRE_HALF_WIDTH + 1e-9
    assert 0 < centre.sum() < len(powder)
    expected = np.count_nonzero(powder.wiped & centre) / np.count_nonzero(centre)
    assert powder.fraction_removed_at(powders.MIN_PRESSURE, band_half_width=powders.CENTRE_HALF_WIDTH) == pytest.approx(expected)
    assert powder.fraction_removed_at(powders.MIN_PRESSURE) == pytest.approx(powder.fraction_removed)


def test_pressing_without_sliding_keeps_the_powder(bathing):
    powder = _wipe(bathing, pressure=3.0 * powders.MIN_PRESSURE, step=0.0, ticks=5)
    assert powder.remaining == len(powder)


def test_a_cloth_lifted_off_the_skin_does_not_wipe(bathing):
    powder = powders.Powder(bathing)
    capsules = bathing.limb_capsules_world()
    pose = traversal.surface_pose(capsules[1], 0.5, washcloth.THICKNESS + 0.005, -1.0)  # face 7 mm above the skin
    cloth = FakeCloth(bathing.model, pose, 3.0 * powders.MIN_PRESSURE)
    powder._cloth = cloth
    for _ in range(4):
        powder.update(bathing)
        cloth.pose[:3, 3] += 0.01 * pose[:3, 0]
    assert powder.remaining == len(powder)
    assert powder.fraction_removed_at(0.0) == 0.0  # even a 0 Pa rule needs the cloth on the particle


def test_the_rule_rejects_nonsense(bathing):
    with pytest.raises(ValueError):
        powders.Powder(bathing, wipe_distance=0.0)
    with pytest.raises(ValueError):
        powders.Powder(scene.build_scene("training", "dressing"))
