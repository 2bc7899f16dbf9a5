"""The powder and the wipe rule: a touching, sliding cloth removes a particle; touch or sliding alone does not."""

import mujoco
import numpy as np
import pytest

from capsim.world import powder as powders
from capsim.world import scene, traversal, washcloth


@pytest.fixture(scope="module")
def bathing() -> scene.Scene:
    return scene.build_scene("training", "bathing_arm")


class Pressed:
    """The scene's cloth laid flat on the forearm's top line at its middle, each of its triangles
    reported touching with `force` (N) while `touching`, and moved by the test."""

    def __init__(self, built: scene.Scene, force: float, lift: float = 0.0):
        self.built, self.force, self.touching = built, force, True
        cloth = built.cloth
        capsules = built.limb_capsules_world()
        self.pose = traversal.surface_pose(capsules[1], 0.5, cloth.thickness + lift, -1.0)
        self.offset = np.zeros(3)
        self.original = cloth.contacts
        cloth.contacts = self.contacts

    def contacts(self, data):
        count = len(self.built.cloth.triangles)
        if not self.touching:
            return np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0)
        return np.arange(count), np.zeros((count, 3)), np.full(count, self.force)

    def place(self) -> None:
        """Put the cloth's vertices flat under the plate pose, shifted by `offset`."""
        cloth, data = self.built.cloth, self.built.data
        world = self.pose[:3, 3] + self.offset + cloth.rest_layout() @ self.pose[:3, :3].T
        data.qpos[cloth.qpos_index] = world - self.built.model.body_pos[cloth.bodies]
        mujoco.mj_kinematics(self.built.model, data)

    def restore(self) -> None:
        self.built.cloth.contacts = self.original


def _wipe(built: scene.Scene, force: float, step: float, ticks: int, lift: float = 0.0, **rule) -> powders.Powder:
    """Press the cloth on the forearm's middle with `force` (N) per triangle and move it `step` (m)
    along the limb per tick."""
    pressed = Pressed(built, force, lift)
    try:
        powder = powders.Powder(built, **rule)
        for _ in range(ticks + 1):
            pressed.place()
            powder.update(built)
            pressed.offset += step * pressed.pose[:3, 0]
    finally:
        pressed.restore()
    return powder


def _under_the_middle(built: scene.Scene, powder: powders.Powder) -> np.ndarray:
    """Particles on the forearm within 1 cm of its middle along the axis and on the top line."""
    capsules = built.limb_capsules_world()
    length = np.linalg.norm(capsules[1, 3:6] - capsules[1, :3])
    return (powder._index == 1) & (np.abs(powder._angle) < 1e-6) & (np.abs(powder._fraction - 0.5) * length < 0.01)


def test_the_powder_covers_the_forearm_and_upper_arm_to_three_centimetres(bathing):
    powder = powders.Powder(bathing)
    assert len(powder) > 100 and powder.remaining == len(powder) and powder.fraction_removed == 0.0
    assert set(np.unique(powder._index)) == {0, 1}
    assert powder.arc.max() == pytest.approx(powders.EXTENDED_HALF_WIDTH)
    assert powder.arc[powder.visible].max() == pytest.approx(powders.BAND_HALF_WIDTH)
    assert len(powder) == np.count_nonzero(powder.visible) < len(powder.slid)


def test_touch_and_sliding_wipe_a_particle(bathing):
    powder = _wipe(bathing, force=0.01, step=0.01, ticks=3)
    middle = _under_the_middle(bathing, powder)
    assert middle.sum() >= 1
    assert np.all(powder.wiped[middle])
    assert 0.0 < powder.fraction_removed < 1.0
    assert powder.remaining == len(powder) - np.count_nonzero(powder.wiped & powder.visible)
    assert powder.contact_fraction == 1.0


def test_a_threshold_keeps_what_is_pressed_too_lightly(bathing):
    light = 0.5 * powders.KONYA_PRESSURE * washcloth.ELEMENT_AREA  # half of 5 mmHg on every triangle
    powder = _wipe(bathing, force=light, step=0.01, ticks=3, min_pressure=powders.KONYA_PRESSURE)
    assert powder.remaining == len(powder)
    # The history knows what a lower threshold would have done.
    middle = _under_the_middle(bathing, powder)
    assert powder.fraction_removed_at(0.4 * powders.KONYA_PRESSURE) >= middle.sum() / len(powder)
    assert powder.fraction_removed_at(powders.KONYA_PRESSURE) == 0.0


def test_the_bands_and_the_arc_curve_count_their_own_particles(bathing):
    powder = _wipe(bathing, force=0.01, step=0.01, ticks=3)
    centre = powder.arc <= powders.CENTRE_HALF_WIDTH + 1e-9
    assert 0 < centre.sum() < len(powder)
    expected = np.count_nonzero(powder.wiped & centre) / np.count_nonzero(centre)
    assert powder.fraction_removed_at(0.0, band_half_width=powders.CENTRE_HALF_WIDTH) == pytest.approx(expected)
    assert powder.fraction_removed_at(0.0) == pytest.approx(powder.fraction_removed)
    curve = powder.removed_by_arc()
    assert list(curve) == ["0", "1", "2", "3"]
    rings = np.round(powder.arc / powders.SPACING)
    assert curve["0"] == pytest.approx(powder.wiped[rings == 0].mean())


def test_pressing_without_sliding_keeps_the_powder(bathing):
    powder = _wipe(bathing, force=1.0, step=0.0, ticks=5)
    assert powder.remaining == len(powder)


def test_a_cloth_off_the_particles_does_not_wipe(bathing):
    powder = _wipe(bathing, force=1.0, step=0.01, ticks=4, lift=0.02)  # 2 cm above the skin
    assert powder.remaining == len(powder)
    assert powder.fraction_removed_at(0.0) == 0.0  # even a 0 Pa rule needs the cloth on the particle


def test_no_contact_no_wipe(bathing):
    pressed = Pressed(bathing, 1.0)
    pressed.touching = False
    try:
        powder = powders.Powder(bathing)
        for _ in range(4):
            pressed.place()
            powder.update(bathing)
            pressed.offset += 0.01 * pressed.pose[:3, 0]
    finally:
        pressed.restore()
    assert powder.remaining == len(powder) and powder.contact_fraction == 0.0
    assert np.all(np.isnan(powder.history[-1][0]))


def test_the_rule_rejects_nonsense(bathing):
    with pytest.raises(ValueError):
        powders.Powder(bathing, wipe_distance=0.0)
    with pytest.raises(ValueError):
        powders.Powder(bathing, min_pressure=-1.0)
    with pytest.raises(ValueError):
        powders.Powder(scene.build_scene("training", "dressing"))
