"""The washcloth flex: its pile's static deflection against E A / t and what the F/T sensor reads, its drape."""

import mujoco
import numpy as np
import pytest

from capsim.world import scene, tissue, washcloth

FACE_Z = -0.06
"""The electrode face (sensor site) in the tool's root frame (assets/sensor_tool.xml)."""
SKIN_RADIUS = 1.0
"""A limb capsule so wide that the skin under the plate falls by under 1 mm."""


def _tool_over_flat_skin() -> tuple[mujoco.MjModel, mujoco.MjData, washcloth.Washcloth]:
    """The tool alone (fixed in the world), its cloth laid flat, over a wide mocap capsule of stiff
    tissue and no adhesion that collides like the limb."""
    spec = mujoco.MjSpec.from_file(str(scene.TOOL_XML))
    spec.option.timestep = scene.TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    skin = spec.worldbody.add_body(name="limb_0", mocap=True, pos=[0.13, 0.0, -1.0], quat=[0.7071068, 0, 0.7071068, 0])
    skin.add_geom(name="limb_0", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[SKIN_RADIUS, 0.3, 0], contype=2, conaffinity=1)
    washcloth.attach(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    cloth = washcloth.Washcloth(model, ("limb_0",))
    cloth.configure()
    tissue.soften(model, cloth.limb_geoms, contact_mass=cloth.contact_mass, contact_area=washcloth.ELEMENT_AREA,
                  friction=washcloth.FRICTION, adhesion=0.0, modulus=2e7)
    cloth.lay_on(data)
    return model, data, cloth


def _press(model, data, compression: float) -> None:
    """Raise the skin's crown `compression` into the uncompressed cloth and let it settle."""
    data.mocap_pos[0, 2] = FACE_Z - washcloth.THICKNESS + compression - SKIN_RADIUS
    for _ in range(1500):
        mujoco.mj_step(model, data)


@pytest.mark.parametrize("compression", [0.001, 0.003])
def test_the_pile_deflects_as_its_modulus_says(compression):
    model, data, cloth = _tool_over_flat_skin()
    _press(model, data, compression)
    # The tissue is 100x stiffer than the pile: each attached vertex gives by the imposed depth, less
    # the fall of the skin across the capsule, y^2 / 2R.
    y = cloth.grid[cloth.attached, 1]
    np.testing.assert_allclose(cloth.compressions(data), compression - y**2 / (2 * SKIN_RADIUS), atol=1e-4)
    stiffness = washcloth.COMPRESSIVE_MODULUS * cloth.attached_area / washcloth.THICKNESS
    pile = stiffness * cloth.compressions(data).sum()
    # The F/T sensor (untared: minus the weight of what hangs below it) reads what the pile transmits.
    weight = model.body_subtreemass[model.body("sensor_tool").id] * 9.81
    np.testing.assert_allclose(data.sensor("ft_force").data, [0.0, 0.0, weight - pile], atol=0.02 * pile + 0.01)
    # The skin carries the pile's push and the cloth's weight.
    _, _, forces = cloth.contacts(data)
    assert forces.sum() == pytest.approx(pile + washcloth.MASS * 9.81, rel=0.03)


def test_the_flex_has_the_cloths_mass_shell_and_attachments():
    model, data, cloth = _tool_over_flat_skin()
    assert model.body_mass[cloth.bodies].sum() == pytest.approx(washcloth.MASS)
    assert len(cloth.bodies) == washcloth.GRID**2 and cloth.attached.sum() == 25
    young, thickness = washcloth.shell()
    assert young * thickness == pytest.approx(washcloth.TENSILE_STIFFNESS)
    assert young * thickness**3 / (12 * (1 - washcloth.POISSON**2)) == pytest.approx(washcloth.BENDING_RIGIDITY)
    assert cloth.thickness == pytest.approx(washcloth.THICKNESS)
    # Laid flat: the attached vertices sit on their anchors, the cloth's skin side a thickness below the face.
    np.testing.assert_allclose(cloth.compressions(data), 0.0, atol=1e-12)
    assert cloth.positions(data)[:, 2] == pytest.approx(FACE_Z - 0.5 * washcloth.THICKNESS)


def test_configure_changes_the_thickness_and_the_pile():
    model, data, cloth = _tool_over_flat_skin()
    before = model.eq_solref[cloth.equalities, 0].copy()
    cloth.configure(thickness=0.016, modulus=5e3)
    assert cloth.thickness == pytest.approx(0.016)
    # E A / t doubles with E and falls with t: the time constant goes as 1 / sqrt(k).
    ratio = (5e3 / 0.016) / (washcloth.COMPRESSIVE_MODULUS / washcloth.THICKNESS)
    np.testing.assert_allclose(model.eq_solref[cloth.equalities, 0], before / np.sqrt(ratio))
    for bad in (0.0, -0.01, np.nan, washcloth.MAX_THICKNESS + 0.001):
        with pytest.raises(ValueError):
            cloth.configure(thickness=bad)
    with pytest.raises(ValueError):
        cloth.configure(modulus=-1.0)


def test_on_a_leg_the_cloth_drapes_beyond_the_plate_and_comes_to_rest():
    built = scene.build_scene("training", "bathing_leg", start_height=0.01)
    built.step(250)  # the start hold's half second: the cloth drapes and settles
    cloth, data = built.cloth, built.data
    elements, _, forces = cloth.contacts(data)
    assert len(elements) > 20
    # Triangles with no attached vertex touch the skin: the overhang lies on the leg.
    free = ~cloth.attached[cloth.triangles[elements]].any(axis=1)
    assert free.sum() >= 5
    # It has come to rest on the skin, and no rigid part of the tool touches the leg.
    assert np.abs(data.qvel[cloth.dof_index]).max() < 0.01
    assert forces.sum() > 0.0
    assert built.data.ncon == len(elements)


def test_a_scene_without_the_cloth_has_no_flex():
    dressing = scene.build_scene("training", "dressing")
    assert dressing.cloth is None and dressing.model.nflex == 0 and dressing.ik_model is dressing.model
    with pytest.raises(ValueError):
        scene.dress_cloth(dressing)
