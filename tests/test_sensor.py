"""The six-electrode sensor: layout, physics of the readings, covers, modes and bad input."""

import numpy as np
import pytest

from capsim.sensing import electrostatics, meshing
from capsim.sensing.layout import ELECTRODE_SIZE, Resolution, electrode_centers
from capsim.sensing.sensor import Sensor

# A coarse mesh keeps these qualitative tests fast; accuracy is tested in test_fastpath.py
# and measured by `python -m capsim.bench capacitance`.
COARSE = Resolution(electrode_divisions=4, limb_size_ratio=1.0, limb_min_size=0.006,
                    limb_max_size=0.04, cloth_divisions=(6, 4))
FREE = np.zeros((0, 7))


def forearm(gap: float, radius: float = 0.04, lateral: float = 0.0) -> np.ndarray:
    """A straight limb along x, `gap` below the electrode face."""
    z = -(gap + radius)
    return np.array([[-0.25, lateral, z, 0.25, lateral, z, radius]])


def reference(sensor: Sensor, capsules: np.ndarray, mode: str = "grounded") -> np.ndarray:
    return sensor.capacitance(capsules, method="reference", mode=mode)


@pytest.fixture(scope="module")
def bare() -> Sensor:
    return Sensor(resolution=COARSE, body_ground_capacitance=None)


def test_layout_and_ordering():
    sensor = Sensor()
    meshes = sensor.electrodes()
    assert len(meshes) == 6
    centres = electrode_centers()
    for mesh, centre in zip(meshes, centres):
        assert mesh.area == pytest.approx(ELECTRODE_SIZE**2)
        assert np.allclose(mesh.vertices[:, 2], 0.0)
        assert np.allclose(mesh.vertices.mean(axis=0)[:2], centre[:2], atol=1e-9)
    # Row-major: row 0 at +y, x ascending; 42.5 mm and 55 mm pitches.
    assert np.allclose(centres[:3, 1], 0.0275) and np.allclose(centres[3:, 1], -0.0275)
    assert np.allclose(np.diff(centres[:3, 0]), 0.0425)


def test_free_space_values_and_mirror_symmetry(bare):
    c = reference(bare, FREE)
    assert c.shape == (6,)
    # A lone 3 cm square has C = 0.3607 * 4 pi eps0 * side... ~1.2 pF; neighbours add a little.
    assert np.all((c > 1.0e-12) & (c < 2.0e-12))
    # The electrode meshes are mirror symmetric, so the solve is too, to rounding.
    assert np.allclose(c, c[[2, 1, 0, 5, 4, 3]], rtol=1e-9)  # x -> -x
    assert np.allclose(c, c[[3, 4, 5, 0, 1, 2]], rtol=1e-9)  # y -> -y


def test_increase_grows_as_the_limb_approaches(bare):
    c0 = reference(bare, FREE)
    increases = [reference(bare, forearm(g)) - c0 for g in (0.10, 0.03, 0.01)]
    assert np.all(increases[0] > 0)
    assert np.all(increases[1] > increases[0]) and np.all(increases[2] > increases[1])


def test_increase_grows_with_the_limb_radius(bare):
    c0 = reference(bare, FREE)
    thin, thick = (reference(bare, forearm(0.03, r)) - c0 for r in (0.03, 0.07))
    assert np.all(thick > thin)


def test_lateral_offset_mirrors_rows(bare):
    left = reference(bare, forearm(0.02, lateral=0.03))
    right = reference(bare, forearm(0.02, lateral=-0.03))
    assert np.allclose(left, right[[3, 4, 5, 0, 1, 2]], rtol=1e-6)
    assert left[:3].mean() > left[3:].mean()  # the row above the limb reads more


def test_floating_neighbours_read_less_than_grounded(bare):
    # touchRead: C_meas = C_ii - C_iF (C_FF + C_stray)^-1 C_Fi + C_stray, and the subtracted
    # quadratic form is positive, so a floating reading less its own stray is below C_ii.
    stray = np.array(bare.stray_capacitance)
    for capsules in (FREE, forearm(0.02)):
        grounded = reference(bare, capsules, "grounded")
        floating = reference(bare, capsules, "floating")
        assert np.all(floating - stray < grounded)
        assert np.all(floating - stray > 0.9 * grounded)


def test_floating_matches_the_design_formula(bare):
    network = bare.reference_network(forearm(0.02))
    c = network.maxwell
    stray = np.array(bare.stray_capacitance)
    expected = []
    for i in range(6):
        f = [j for j in range(6) if j != i]
        cff = c[np.ix_(f, f)] + np.diag(stray[f])
        expected.append(c[i, i] - c[i, f] @ np.linalg.solve(cff, c[f, i]) + stray[i])
    assert np.allclose(network.readings("floating"), expected, rtol=1e-9)


def test_body_coupling_lowers_the_increase_by_at_most_a_few_percent():
    earthed = Sensor(resolution=COARSE, body_ground_capacitance=None)
    coupled = Sensor(resolution=COARSE, body_ground_capacitance=200e-12)
    c0 = reference(earthed, FREE)
    a = reference(earthed, forearm(0.01)) - c0
    b = reference(coupled, forearm(0.01)) - c0
    assert np.all(b < a) and np.all(b > 0.9 * a)


def test_gown_is_nearly_transparent(bare):
    gown = Sensor(cover="gown", resolution=COARSE, body_ground_capacitance=None)
    c0 = reference(bare, FREE)
    assert np.allclose(reference(gown, FREE), c0)
    dry = reference(bare, forearm(0.03)) - c0
    gowned = reference(gown, forearm(0.03)) - c0
    assert np.all(gowned > dry) and np.all(gowned < 1.02 * dry)


def test_wet_cloth_differs_substantially_from_dry():
    dry = Sensor(resolution=COARSE)
    wet = Sensor(cover="wet_cloth", resolution=COARSE)
    free_dry, free_wet = reference(dry, FREE, "floating"), reference(wet, FREE, "floating")
    # The floating cloth couples every electrode to its neighbours: the baseline rises ~1 pF.
    assert np.all(free_wet > free_dry + 0.5e-12)
    near_dry = reference(dry, forearm(0.012), "floating") - free_dry
    near_wet = reference(wet, forearm(0.012), "floating") - free_wet
    # The cloth sits between electrodes and limb: the response is weaker and spatially blurred
    # (centre and corner electrodes read more alike).
    assert np.all(near_wet < 0.8 * near_dry)
    contrast = lambda c: c[0] / c[1]  # corner over middle electrode
    assert contrast(near_wet) < contrast(near_dry)


def test_cloth_network_is_an_rc_solve():
    wet = Sensor(cover="wet_cloth", resolution=COARSE)
    network = wet.reference_network(forearm(0.03))
    n_cloth = len(network.cloth_contact)
    assert network.maxwell.shape == (6 + n_cloth + 1,) * 2
    assert len(network.cloth_links) > n_cloth  # a connected sheet
    assert np.all(network.cloth_contact == 0)  # 3 cm below: off the skin
    # A very resistive cloth decouples: the readings approach the dry ones.
    from dataclasses import replace
    insulating = replace(wet, cloth_sheet_resistance=1e15)
    dry = Sensor(resolution=COARSE)
    a = reference(insulating, forearm(0.03), "floating")
    b = reference(wet, forearm(0.03), "floating")
    c = reference(dry, forearm(0.03), "floating")
    assert np.all(np.abs(a - c) < np.abs(b - c))


def test_eliminating_the_cloth_nodes_keeps_the_readings():
    wet = Sensor(cover="wet_cloth", resolution=COARSE)
    network = wet.reference_network(forearm(0.006))  # pressed into the cloth: contact links
    assert np.any(network.cloth_contact > 0)
    reduced = network.reduced()
    assert reduced.shape == (7, 7) and np.iscomplexobj(reduced)
    assert np.allclose(reduced, reduced.T, rtol=1e-10, atol=0)
    # The full nodal solve, written out: every cloth panel a node, strays on the pins.
    n, omega = len(network.maxwell), 2 * np.pi * wet.frequency
    y = 1j * omega * network.maxwell.astype(complex)
    links = [(int(a) + 6, int(b) + 6, g) for a, b, g in network.cloth_links]
    links += [(6 + k, n - 1, g) for k, g in enumerate(network.cloth_contact) if g > 0]
    for a, b, g in links:
        y[[a, b], [a, b]] += g
        y[a, b] -= g
        y[b, a] -= g
    y[n - 1, n - 1] += 1j * omega * wet.body_ground_capacitance
    y[range(6), range(6)] += 1j * omega * np.array(wet.stray_capacitance)
    full = (1 / np.linalg.inv(y)[range(6), range(6)]).imag / omega
    assert np.allclose(network.readings("floating"), full, rtol=1e-12)
    # Without a cloth the reduced network is the Maxwell matrix itself.
    bare_network = Sensor(resolution=COARSE).reference_network(forearm(0.03))
    assert bare_network.reduced() is bare_network.maxwell


def test_cloth_solve_is_mirror_symmetric():
    wet = Sensor(cover="wet_cloth", resolution=COARSE)
    c = reference(wet, FREE, "grounded")
    assert np.allclose(c, c[[2, 1, 0, 5, 4, 3]], rtol=1e-9)
    assert np.allclose(c, c[[3, 4, 5, 0, 1, 2]], rtol=1e-9)


def test_batched_shapes(bare):
    batch = np.stack([forearm(0.05), forearm(0.08)])
    got = reference(bare, batch)
    assert got.shape == (2, 6)
    # Each batch entry is its own pose: the same as solving it alone, and the nearer limb reads more.
    for pose, row in zip(batch, got):
        np.testing.assert_allclose(row, reference(bare, pose), rtol=1e-8)  # to solver round-off
    assert np.all(got[0] > got[1])
    fast = bare.capacitance(batch[None], method="fast", mode="floating")
    assert fast.shape == (1, 2, 6)
    np.testing.assert_allclose(fast[0, 1], bare.capacitance(batch[1], method="fast", mode="floating"), rtol=1e-8)
    assert np.all(fast[0, 0] > fast[0, 1])


@pytest.mark.parametrize(
    "capsules, message",
    [
        (np.array([[-0.2, 0, -0.1, 0.2, 0, -0.1, -0.02]]), "radii must be positive"),
        (np.array([[-0.2, 0, -0.03, 0.2, 0, -0.03, 0.04]]), "cuts through the electrode face"),
        (np.array([[-0.2, 0, np.nan, 0.2, 0, -0.1, 0.04]]), "NaN"),
        (np.zeros((2, 6)), "shape"),
        (np.zeros(7), "shape"),
    ],
)
def test_bad_capsules_raise(capsules, message):
    for method in ("reference", "fast"):
        with pytest.raises(ValueError, match=message):
            Sensor().capacitance(capsules, method=method)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="cover"):
        Sensor(cover="towel")
    with pytest.raises(ValueError, match="mode"):
        Sensor().capacitance(FREE, mode="shielded")
    with pytest.raises(ValueError, match="method"):
        Sensor().capacitance(FREE, method="exact")
    with pytest.raises(ValueError, match="stray"):
        Sensor(stray_capacitance=(1e-12,) * 5)


def test_reference_is_deterministic(bare):
    assert np.array_equal(reference(bare, forearm(0.04)), reference(bare, forearm(0.04)))


def test_exact_constant_is_si():
    import scipy.constants

    assert electrostatics.EPS0 == pytest.approx(scipy.constants.epsilon_0, rel=1e-9)  # F/m, CODATA
    # And the solver answers in farads: a 10 cm sphere is 11.1 pF (4 pi eps0 R), not 11.1 or 1e-13.
    c = electrostatics.capacitance_matrix([meshing.sphere(0.1, 3)])[0, 0]
    assert c == pytest.approx(4 * np.pi * scipy.constants.epsilon_0 * 0.1, rel=5e-3)


def test_strays_given_as_an_array_are_kept_as_a_tuple():
    sensor = Sensor(stray_capacitance=np.full(6, 8e-12))
    assert sensor.stray_capacitance == (8e-12,) * 6
    assert hash(sensor) == hash(Sensor(stray_capacitance=(8e-12,) * 6))  # the fast path caches per sensor
