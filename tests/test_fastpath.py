"""The fast path: its building blocks and its agreement with the reference solver."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from capsim import resources
from capsim.sensing import layout, limb_samples, reference
from capsim.sensing.fastpath import features
from capsim.sensing.fastpath import surrogate as fastpath
from capsim.sensing.fastpath.fitting import mirror
from capsim.sensing.fastpath.solves import geometry_sensor, load_poses, tolerance
from capsim.sensing.layout import Resolution
from capsim.sensing.sensor import Sensor

VALIDATION = Path(__file__).resolve().parent.parent / "experiments" / "data"


def test_probes_are_mirror_symmetric():
    probes = features.probe_points()
    for axis in (0, 1):
        flipped = probes.copy()
        flipped[:, axis] *= -1
        # Every mirrored probe is a probe.
        d = np.linalg.norm(flipped[:, None] - probes[None], axis=-1).min(axis=1)
        assert np.all(d < 1e-12)


def test_features_follow_the_limb():
    near = np.array([[-0.2, 0, -0.05, 0.2, 0, -0.05, 0.04]])
    far = np.array([[-0.2, 0, -0.15, 0.2, 0, -0.15, 0.04]])
    f_near, f_far = features.features(near), features.features(far)
    n_probes, n_plate = len(features.probe_points()), 35
    assert f_near.shape == (n_probes + 4 * n_plate,)  # distances; direction and radius on the plate
    # At the plate centre the signed distance is the gap, 1 cm: log(1 cm / 1 cm) = 0.
    centre = np.argmin(np.linalg.norm(features.probe_points(), axis=1))
    assert f_near[centre] == pytest.approx(0.0, abs=1e-9)
    assert np.all(f_far[:35] > f_near[:35])
    assert features.features(np.stack([near, far])).shape == (2, len(f_near))


def test_cloth_features_follow_the_reference_contact_rule():
    sensor = Sensor(cover="wet_cloth")
    # Skin 3 mm under the cloth's mid-plane (touching) over x > 0, far from it over x < 0.
    limb = np.array([[0.01, -0.2, -0.008 - 0.05, 0.01, 0.2, -0.008 - 0.05, 0.05]])
    quads = np.prod(sensor.resolution.cloth_divisions)
    got = features.cloth_features(limb[None].astype(np.float32), fastpath.fit_parameters(sensor))[0]
    assert got.shape == (2 * quads,)
    _, _, contact = reference._cloth_panels(sensor, limb)
    touching = got[quads:]
    # The fractions are those of the reference's panels (two per quad), and they switch on
    # only where the skin is within half the cloth's thickness.
    assert touching.sum() * 2 == pytest.approx(np.count_nonzero(contact))
    assert 0 < touching.sum() < quads
    assert features.features(limb, cloth=fastpath.fit_parameters(sensor)).shape == (len(features.features(limb)) + 2 * quads,)


def test_torch_circuit_is_the_sensor_circuit():
    import torch

    from capsim.sensing.circuit import measure
    from capsim.sensing.fastpath.fitting import (
        ReadingsLoss,
        circuit_readings,
        decode_torch,
    )

    poses = load_poses(VALIDATION / "fastpath_validation_cloth")
    sensor = geometry_sensor("cloth")
    change = poses.maxwell[:20].copy()
    change[:, :6, :6] -= poses.free_space
    y = fastpath.encode(change)
    mean, std = y.mean(0), y.std(0) + 1e-6
    loss = ReadingsLoss.build(0.1, sensor, y, poses.free_space, mean, std)
    expected = np.concatenate([measure(sensor, poses.maxwell[:20], True, m) for m in ("grounded", "floating")], -1)
    assert np.allclose(loss.readings, expected, rtol=1e-9)
    readings, tol, mean_t, std_t, fixed, stray = loss.torch_terms()
    got = circuit_readings(decode_torch(torch.tensor((y - mean) / std), mean_t, std_t, 7), fixed, stray)
    assert np.allclose(got.numpy(), expected * 1e12, rtol=1e-9)
    assert np.all(tol.numpy() >= 0.002 - 1e-12)


def test_encode_decode_round_trip():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 7, 7)) * 1e-13
    a = a + np.swapaxes(a, -1, -2)
    assert np.allclose(fastpath.decode(fastpath.encode(a), 7), a, rtol=1e-12, atol=1e-30)


def test_encode_decode_round_trip_complex():
    rng = np.random.default_rng(2)
    a = (rng.normal(size=(3, 7, 7)) + 1j * rng.normal(size=(3, 7, 7))) * 1e-13
    a = a + np.swapaxes(a, -1, -2)
    encoded = fastpath.encode(a)
    assert encoded.shape == (3, 56) and not np.iscomplexobj(encoded)
    assert np.allclose(fastpath.decode(encoded, 7), a, rtol=1e-12, atol=1e-30)


@pytest.mark.parametrize("cover", ["none", "wet_cloth"])
def test_mirror_maps_reference_solutions(cover):
    coarse = Resolution(electrode_divisions=4, limb_size_ratio=1.0, limb_min_size=0.006, cloth_divisions=(6, 4))
    sensor = Sensor(cover=cover, resolution=coarse)
    limb = np.array([[-0.2, 0.02, -0.04, 0.2, 0.01, -0.05, 0.04]])
    m = sensor.reference_network(limb).reduced()
    for axis in (0, 1):
        flipped, expected = mirror(limb, m, axis)
        # The mirrored limb is meshed anew, so the two agree to discretisation accuracy; a
        # wrong electrode permutation would be off by tens of percent.
        got = sensor.reference_network(flipped).reduced()
        assert np.allclose(got, expected, rtol=3e-3, atol=1e-16)


def test_cloth_fast_path_leaves_the_circuit_free_but_not_the_cloth():
    limb = np.array([[-0.2, 0.0, -0.06, 0.2, 0.0, -0.06, 0.04]])
    wet = Sensor(cover="wet_cloth")
    low = Sensor(cover="wet_cloth", stray_capacitance=(5e-12,) * 6, body_ground_capacitance=None)
    a, b = wet.capacitance(limb, "fast", "floating"), low.capacitance(limb, "fast", "floating")
    assert np.all(b < a - 1e-12)  # the strays enter the floating reading
    with pytest.raises(ValueError, match="cloth_sheet_resistance"):
        Sensor(cover="wet_cloth", cloth_sheet_resistance=1e5).capacitance(limb, "fast", "floating")


def test_a_fit_is_compared_with_the_sensor_that_asks(tmp_path, monkeypatch):
    limb = np.array([[-0.2, 0.0, -0.06, 0.2, 0.0, -0.06, 0.04]])
    shipped = fastpath.shipped_surrogate("cloth")
    assert shipped.fitted_with == fastpath.fit_parameters(Sensor(cover="wet_cloth"))
    # A file fitted with another cloth refuses the default sensor, whatever the module defaults say.
    stale = replace(shipped, fitted_with={**shipped.fitted_with, "cloth_thickness": 0.012})
    monkeypatch.setattr(fastpath, "shipped_surrogate", lambda geometry: stale)
    with pytest.raises(ValueError, match="cloth_thickness"):
        Sensor(cover="wet_cloth").capacitance(limb, "fast", "floating")
    assert Sensor(cover="wet_cloth", cloth_thickness=0.012).capacitance(limb, "fast", "floating").shape == (6,)
    # ... and a change of the layout a bare fit was made for is refused too.
    bare = fastpath.Surrogate.load(fastpath.surrogate_path("bare"))
    monkeypatch.setattr(fastpath, "shipped_surrogate", lambda geometry: bare)
    monkeypatch.setattr(layout, "PITCH_X", 0.045)
    with pytest.raises(ValueError, match="PITCH_X"):
        Sensor().capacitance(limb, "fast", "floating")


def test_a_file_without_its_record_is_refused(tmp_path):
    shipped = fastpath.shipped_surrogate("bare")
    replace(shipped, fitted_with=None).save(tmp_path / "old.npz")
    assert fastpath.Surrogate.load(tmp_path / "old.npz").fitted_with is None
    (tmp_path / "old.json").write_text('{"npz_sha256": "0", "fitted_with": {"geometry": "bare"}}')
    assert fastpath.Surrogate.load(tmp_path / "old.npz").fitted_with is None  # a record of another file
    with pytest.raises(ValueError, match="no record"):
        fastpath.check_fit(fastpath.Surrogate.load(tmp_path / "old.npz"), Sensor())
    shipped.save(tmp_path / "new.npz")  # a new fit carries its record inside
    assert fastpath.Surrogate.load(tmp_path / "new.npz").fitted_with == shipped.fitted_with


def test_surrogate_save_load_round_trip(tmp_path):
    shipped = fastpath.shipped_surrogate("bare")
    path = tmp_path / "s.npz"
    shipped.save(path)
    loaded = fastpath.Surrogate.load(path)
    limb = np.array([[-0.2, 0.0, -0.08, 0.2, 0.0, -0.08, 0.05]])
    assert np.array_equal(loaded.maxwell(limb), shipped.maxwell(limb))


def test_fast_free_space_equals_the_reference():
    poses = load_poses(VALIDATION / "fastpath_validation_bare")
    with np.load(VALIDATION / "fastpath_validation_bare" / "free_space.npz", allow_pickle=False) as free:
        for mode in ("grounded", "floating"):
            fast = Sensor().capacitance(np.zeros((0, 7)), "fast", mode)
            assert np.allclose(fast, free[mode], rtol=1e-9)
    assert len(poses.capsules) >= 500


def test_stored_validation_matches_the_current_reference():
    poses = load_poses(VALIDATION / "fastpath_validation_bare")
    sensor = geometry_sensor("bare")
    i = int(np.argmax(poses.grounded.sum(axis=1) * (poses.kind == "straight")))
    got = sensor.capacitance(poses.capsules[i], "reference", "grounded")
    assert np.allclose(got, poses.grounded[i], rtol=1e-9)


# Both fast paths meet the target: >= 95 % of the poses within tolerance in both modes.


@pytest.mark.parametrize("geometry", ["bare", "cloth"])
@pytest.mark.parametrize("mode", ["grounded", "floating"])
def test_fast_agrees_with_reference_on_validation_poses(geometry, mode):
    folder = VALIDATION / f"fastpath_validation_{geometry}"
    poses = load_poses(folder)
    assert len(poses.capsules) >= 500
    sensor = geometry_sensor(geometry)
    with np.load(folder / "free_space.npz", allow_pickle=False) as free:
        baseline = free[mode]
    reference = getattr(poses, mode)
    fast = np.array([sensor.capacitance(c, "fast", mode) for c in poses.capsules])
    within = np.all(np.abs(fast - reference) <= tolerance(reference - baseline), axis=1)
    assert within.mean() >= 0.95, f"{within.mean():.3f} of poses within tolerance"


def test_fast_refuses_to_return_what_it_cannot_compute(monkeypatch):
    from dataclasses import replace

    broken = replace(fastpath.shipped_surrogate("bare"), output_mean=fastpath.shipped_surrogate("bare").output_mean + 1e3)
    monkeypatch.setattr(fastpath, "shipped_surrogate", lambda geometry: broken)
    limb = np.array([[-0.2, 0.0, -0.06, 0.2, 0.0, -0.06, 0.04]])
    with pytest.raises(ValueError, match="outside the fast path's fitted range"), np.errstate(all="ignore"):
        Sensor().capacitance(limb, "fast", "grounded")


def test_fast_is_batched_and_deterministic():
    rng = np.random.default_rng(3)
    limbs = np.stack([limb_samples.sample_limb(rng)[1][:1] for _ in range(12)]).reshape(3, 4, 1, 7)
    sensor = Sensor()
    out = sensor.capacitance(limbs, "fast", "floating")
    assert out.shape == (3, 4, 6)
    assert np.array_equal(out, sensor.capacitance(limbs, "fast", "floating"))
    assert np.allclose(out[1, 2], sensor.capacitance(limbs[1, 2], "fast", "floating"))
    assert sensor.capacitance(np.zeros((5, 0, 7)), "fast", "grounded").shape == (5, 6)


def test_fast_increase_is_monotonic_in_gap():
    sensor = Sensor()
    gaps = np.linspace(0.005, 0.15, 30)
    limbs = np.array([[[-0.25, 0.0, -g - 0.04, 0.25, 0.0, -g - 0.04, 0.04]] for g in gaps])
    c = sensor.capacitance(limbs, "fast", "grounded")
    assert np.all(np.diff(c, axis=0) < 0)


def test_fit_is_the_same_on_one_or_two_workers():
    from dataclasses import replace

    from capsim.sensing.fastpath.fitting import fit

    poses = load_poses(VALIDATION / "fastpath_validation_cloth")
    few = replace(poses, capsules=poses.capsules[:8], maxwell=poses.maxwell[:8], grounded=poses.grounded[:8],
                  floating=poses.floating[:8], kind=poses.kind[:8])
    one, two = (fit(few, epochs=2, seed=0, members=2, hidden=8, layers=1, workers=w, readings_weight=0.1)
                for w in (1, 2))
    assert len(one.output_mean) == 56  # the complex network: real and imaginary upper triangles
    for a, b in zip(one.members, two.members):
        for (wa, ba), (wb, bb) in zip(a, b):
            assert np.array_equal(wa, wb) and np.array_equal(ba, bb)


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """The package's fast paths read from a copy in tmp_path (to damage), the cache cleared around."""
    for geometry in ("bare", "cloth"):
        for suffix in (".npz", ".json"):
            source = fastpath.surrogate_path(geometry).with_suffix(suffix)
            (tmp_path / source.name).write_bytes(source.read_bytes())
    monkeypatch.setattr(resources, "fastpath_file", lambda geometry: tmp_path / f"fastpath_{geometry}.npz")
    fastpath.shipped_surrogate.cache_clear()
    yield tmp_path / "fastpath_bare.npz"
    fastpath.shipped_surrogate.cache_clear()


def _damaged(path: Path, damage: str) -> None:
    raw = bytearray(path.read_bytes())
    if damage == "truncated":
        raw = raw[: len(raw) // 2]
    elif damage == "random_middle":
        middle = len(raw) // 2
        raw[middle:middle + 4096] = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    elif damage == "not_npz":
        raw = bytearray(b"weights" * 100)
    else:  # arrays of Python objects, which allow_pickle=False refuses
        with np.load(path, allow_pickle=False) as data:
            arrays = dict(data)
        arrays["input_mean"] = np.array([{"a": 1}], dtype=object)
        np.savez(path, **arrays)
        return
    path.write_bytes(bytes(raw))


@pytest.mark.parametrize("damage", ["truncated", "random_middle", "not_npz", "objects"])
def test_a_damaged_fast_path_file_is_one_clear_error(shipped_copy, damage):
    _damaged(shipped_copy, damage)
    with pytest.raises(ValueError, match="fastpath_bare.npz is not a readable fast-path file .*fastpath_fit") as error:
        Sensor().capacitance(np.zeros((0, 7)))
    assert "\n" not in str(error.value)
    assert Sensor(cover="wet_cloth").capacitance(np.zeros((0, 7))).shape == (6,)  # the other file still reads


@pytest.mark.parametrize("damage", ["pickle", "objects", "truncated"])
def test_fastpath_fit_refuses_a_damaged_pose_file_in_one_line(tmp_path, capsys, damage):
    import pickle

    from capsim import fastpath_fit

    data = tmp_path / "poses"
    data.mkdir()
    source = VALIDATION / "fastpath_validation_bare"
    for name in ("free_space.npz", "chunk_00000.npz"):
        (data / name).write_bytes((source / name).read_bytes())
    chunk = data / "chunk_00000.npz"
    if damage == "pickle":
        chunk.write_bytes(pickle.dumps({"capsules": np.zeros((8, 2, 7))}))
    elif damage == "objects":
        with np.load(chunk, allow_pickle=False) as stored:
            arrays = dict(stored)
        arrays["capsules"] = np.array([None] * 8, dtype=object)
        np.savez(chunk, **arrays)
    else:
        chunk.write_bytes(chunk.read_bytes()[:1000])
    argv = ["--data", str(data), "--samples", "8", "--workers", "1", "--members", "1", "--epochs", "1",
            "--out", str(tmp_path / "fast.npz")]
    assert fastpath_fit.main(argv) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line and not line.startswith("reference solves")]
    assert len(lines) == 1 and lines[0].startswith("python -m capsim.fastpath_fit: error: "), lines
    assert f"{chunk} is not a readable file of solved poses" in lines[0] and "allow_pickle" not in lines[0]
    assert not (tmp_path / "fast.npz").exists()
