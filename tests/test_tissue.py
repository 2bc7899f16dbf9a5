"""Soft tissue through MuJoCo's contact softness: the Winkler indentation F / (E A / h), exactly."""

import mujoco
import numpy as np
import pytest

from capsim.world import scene, tissue, washcloth

RADIUS = 0.05
"""The limb capsule's radius (m): its soft layer is THICKNESS_FRACTION of it."""


def _indenter_on_a_limb(cone: str, friction: float, mass: float) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A small sphere of `mass` (kg) on a vertical slide, resting on the crown of a fixed limb capsule."""
    model = mujoco.MjModel.from_xml_string(f"""<mujoco><option timestep="0.002" cone="{cone}"/><worldbody>
      <geom name="limb_0" type="capsule" fromto="-0.2 0 0 0.2 0 0" size="{RADIUS}" contype="2" conaffinity="1"/>
      <body pos="0 0 {RADIUS + 0.004}"><joint name="press" type="slide" axis="0 0 1"/>
        <geom type="sphere" size="0.004" mass="{mass}" contype="1" conaffinity="2" friction="{friction} 0.005 0.0001"/>
      </body></worldbody><actuator><motor joint="press"/></actuator></mujoco>""")
    return model, mujoco.MjData(model)


@pytest.mark.parametrize("cone, friction", [("pyramidal", 0.7), ("pyramidal", 0.5), ("elliptic", 0.7)])
@pytest.mark.parametrize("modulus", [5e3, tissue.MODULUS, 58.4e3])
def test_the_indentation_is_winklers(cone, friction, modulus):
    mass, area, load = 0.006, washcloth.ELEMENT_AREA, 0.3
    model, data = _indenter_on_a_limb(cone, friction, mass)
    limb = np.array([model.geom("limb_0").id])
    tissue.soften(model, limb, contact_mass=mass, contact_area=area, friction=friction, adhesion=0.0, modulus=modulus)
    data.ctrl[0] = -load + mass * 9.81  # press with `load` beyond the sphere's weight
    for _ in range(4000):
        mujoco.mj_step(model, data)
    indentation = -data.qpos[0]
    stiffness = tissue.winkler_stiffness(modulus, tissue.THICKNESS_FRACTION * RADIUS, area)
    assert indentation == pytest.approx(load / stiffness, rel=1e-6)


def test_the_soft_limb_takes_the_cloths_contacts():
    built = scene.build_scene("training", "bathing_arm")
    model, limb = built.model, built.cloth.limb_geoms
    assert np.all(model.geom_priority[limb] > model.flex_priority[0])
    np.testing.assert_allclose(model.geom_friction[limb, 0], washcloth.FRICTION)
    np.testing.assert_allclose(model.geom_adhesion[limb], washcloth.ADHESION)
    built.step(100)
    for c in range(built.data.ncon):
        contact = built.data.contact[c]
        geom = contact.geom[0] if contact.geom[0] >= 0 else contact.geom[1]
        np.testing.assert_allclose(contact.solref, model.geom_solref[geom])


def test_a_contact_too_stiff_for_the_step_is_refused():
    with pytest.raises(ValueError, match="physics steps"):
        tissue.solref_for(1e7, 0.001, timestep=0.002)
    with pytest.raises(ValueError):
        tissue.solref_for(-1.0, 0.001)
    with pytest.raises(ValueError):
        tissue.soften(scene.build_scene("training", "bathing_arm").model, np.array([0]), contact_mass=0.006,
                      contact_area=1e-4, friction=0.7, adhesion=0.0, modulus=np.nan)
