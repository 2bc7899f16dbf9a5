"""The washcloth: XML agrees with capsim.world.washcloth, static deflection, what the F/T sensor reads."""

import re

import mujoco
import numpy as np
import pytest

from capsim.world import control, scene, traversal, washcloth

FACE_Z = -0.06
"""The electrode face (sensor site) in the tool's root frame (assets/sensor_tool.xml)."""


def test_the_xml_is_the_generated_cloth():
    xml = scene.TOOL_XML.read_text()
    head, body = washcloth.segment_xml().split("\n\n", 1)
    squash = lambda text: re.sub(r"\s+", " ", text).strip()  # noqa: E731
    assert squash(head) in squash(xml)
    assert squash(body) in squash(xml)


def _tool_over_a_block() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The tool alone (fixed in the world) over a flat mocap block that collides like the limb."""
    spec = mujoco.MjSpec.from_file(str(scene.TOOL_XML))
    spec.option.timestep = scene.TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    block = spec.worldbody.add_body(name="limb_0", mocap=True)
    block.add_geom(name="limb_0", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.2, 0.2, 0.01], contype=2, conaffinity=1)
    model = spec.compile()
    return model, mujoco.MjData(model)


@pytest.mark.parametrize("compression", [0.001, 0.003, 0.005])
def test_static_deflection_matches_the_stiffness(compression):
    model, data = _tool_over_a_block()
    cloth = washcloth.Washcloth(model)
    # Raise the block's top face `compression` into the uncompressed cloth and let it settle.
    data.mocap_pos[0] = [0.13, 0.0, FACE_Z - washcloth.THICKNESS + compression - 0.01]
    for _ in range(1500):
        mujoco.mj_step(model, data)
    k = washcloth.element_stiffness()
    assert k == pytest.approx(washcloth.COMPRESSIVE_MODULUS * washcloth.ELEMENT_AREA / washcloth.THICKNESS)
    # The contact is much stiffer than the cloth: each element deflects by the imposed compression.
    np.testing.assert_allclose(cloth.compressions(data), compression, rtol=0.01)
    load = cloth.normal_forces(data).sum()
    assert load == pytest.approx(washcloth.ROWS * washcloth.COLUMNS * k * compression, rel=0.01)
    # The F/T sensor (untared: minus the weight of what hangs below it) reads what the cloth transmits.
    weight = model.body_subtreemass[model.body("sensor_tool").id] * 9.81
    np.testing.assert_allclose(data.sensor("ft_force").data, [0.0, 0.0, weight - load], atol=0.02)
    np.testing.assert_allclose(cloth.transmitted_forces(data).sum(), load, rtol=0.01)


def test_the_stop_holds_the_cloth_at_half_its_thickness():
    model, data = _tool_over_a_block()
    cloth = washcloth.Washcloth(model)
    data.mocap_pos[0] = [0.13, 0.0, FACE_Z - washcloth.THICKNESS + 0.0065 - 0.01]
    for _ in range(1500):
        mujoco.mj_step(model, data)
    q = cloth.compressions(data)
    assert np.all((q > washcloth.MAX_COMPRESSION) & (q < 0.0065))
    # Past the stop the force is the stop's and the contact's, far above the spring's 0.6 N per element,
    # and the stop is at least 30x stiffer than the cloth.
    forces = cloth.transmitted_forces(data)
    assert np.all(forces > 1.5 * washcloth.element_stiffness() * washcloth.MAX_COMPRESSION)
    stop_stiffness = (forces - washcloth.element_stiffness() * q) / (q - washcloth.MAX_COMPRESSION)
    assert np.all(stop_stiffness > 30 * washcloth.element_stiffness())
    np.testing.assert_allclose(forces, cloth.normal_forces(data), rtol=0.05)


def test_the_elements_touch_only_the_limb_and_the_controller_lets_them():
    built = scene.build_scene("training", "collection_arm", cover="wet_cloth")
    names = [washcloth.element_name(i) for i in range(washcloth.ROWS * washcloth.COLUMNS)]
    assert not set(names) & set(built.robot_geom_names)
    for name in names:
        geom = built.model.geom(name)
        assert (geom.contype[0], geom.conaffinity[0]) == (1, 2)  # limb capsules are (2, 1)
    # Pressed onto the forearm, the F/T sensor feels what the cloth transmits. (The compliant arm
    # stops some 3 mm short of the 8 mm target under the cloth's push.)
    ctrl = control.Controller(built, monitor=control.ForceMonitor(50.0))
    ctrl.set_target(traversal.location_pose(built.limb_capsules_world(), "forearm", 0.008))
    ctrl.step(3.0)
    cloth = washcloth.Washcloth(built.model)
    compression = cloth.compressions(built.data)
    assert 0.0005 < compression.max() < washcloth.MAX_COMPRESSION
    transmitted = cloth.transmitted_forces(built.data).sum()
    assert transmitted > 0.3
    np.testing.assert_allclose(built.ft_force()[2], transmitted, rtol=0.1, atol=0.1)


def test_the_skin_contacts_take_the_cloths_friction_and_solref():
    built = scene.build_scene("training", "collection_arm", cover="wet_cloth")
    ctrl = control.Controller(built, monitor=control.ForceMonitor(50.0))
    ctrl.set_target(traversal.location_pose(built.limb_capsules_world(), "forearm", 0.008))
    ctrl.step(1.0)
    elements = {built.model.geom(washcloth.element_name(i)).id for i in range(washcloth.ROWS * washcloth.COLUMNS)}
    contacts = [c for c in built.data.contact[: built.data.ncon] if {int(c.geom1), int(c.geom2)} & elements]
    assert contacts
    for contact in contacts:  # not the limb's default friction 1.0, nor the mean of the two solrefs
        assert contact.friction[0] == pytest.approx(washcloth.FRICTION)
        np.testing.assert_allclose(contact.solref, washcloth.CONTACT_SOLREF)


def test_configure_changes_the_stiffness():
    model, _ = _tool_over_a_block()
    cloth = washcloth.Washcloth(model)
    cloth.configure(modulus=5e3, damping_time=0.1)
    assert model.jnt_stiffness[cloth.joints] == pytest.approx(washcloth.element_stiffness(5e3))
    assert model.dof_damping[cloth.dof_index] == pytest.approx(washcloth.element_stiffness(5e3) * 0.1)


def test_configure_changes_the_thickness_and_what_follows_from_it():
    model, data = _tool_over_a_block()
    cloth = washcloth.Washcloth(model)
    cloth.configure(thickness=0.016)
    assert cloth.thickness == pytest.approx(0.016)
    assert model.jnt_stiffness[cloth.joints] == pytest.approx(washcloth.element_stiffness(thickness=0.016))
    np.testing.assert_allclose(model.jnt_range[cloth.joints, 1], 0.008)  # the stop at half the thickness
    # The thicker cloth reaches 4 mm further down: a block 2 mm into the 16 mm cloth compresses it 2 mm.
    data.mocap_pos[0] = [0.13, 0.0, FACE_Z - 0.016 + 0.002 - 0.01]
    for _ in range(1500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(cloth.compressions(data), 0.002, rtol=0.02)
    for bad in (0.0, -0.01, np.nan, washcloth.MAX_THICKNESS + 0.001):
        with pytest.raises(ValueError, match="thickness"):
            cloth.configure(thickness=bad)
    with pytest.raises(ValueError, match="modulus"):
        cloth.configure(modulus=-1.0)


def test_rest_on_limb_lays_the_cloth_on_the_skin():
    model, data = _tool_over_a_block()
    cloth = washcloth.Washcloth(model)
    data.mocap_pos[0] = [0.13, 0.0, FACE_Z - washcloth.THICKNESS + 0.003 - 0.01]  # 3 mm into the cloth
    cloth.rest_on_limb(data)
    np.testing.assert_allclose(cloth.compressions(data), 0.003, atol=2e-5)
    data.mocap_pos[0, 2] += 0.01  # deeper than the stop: held at the stop
    cloth.rest_on_limb(data)
    np.testing.assert_allclose(cloth.compressions(data), washcloth.MAX_COMPRESSION)
