"""Tests of capsim.loop.record: a recording of a small MuJoCo model reads back with rerun's reader."""

from collections import defaultdict

import mujoco
import numpy as np
import pytest
import rerun.chunk as rc
from matplotlib import colormaps
from scipy.spatial.transform import Rotation

from capsim.constants import LABEL_NAMES
from capsim.loop.record import Recorder

XML = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.01"/>
    <body name="arm" pos="0 0 0.5">
      <joint name="hinge" type="hinge" axis="0 0 1"/>
      <geom name="link" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
      <geom name="block" type="box" size="0.05 0.04 0.03" pos="0.3 0 0"/>
      <geom name="ghost" type="sphere" size="0.05" rgba="1 1 1 0"/>
      <geom name="hidden" type="sphere" size="0.05" group="3"/>
      <body name="tool" pos="0.35 0 0">
        <geom name="ball" type="sphere" size="0.02"/>
        <geom name="can" type="cylinder" size="0.02 0.05"/>
        <geom name="egg" type="ellipsoid" size="0.02 0.03 0.04"/>
        <geom name="tet" type="mesh" mesh="tet"/>
        <site name="sensor" pos="0 0 -0.05"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

FRAMES = 20


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(XML)


def record_frames(recorder, model, frames, start=0):
    data = mujoco.MjData(model)
    for i in range(start, start + frames):
        data.qpos[0] = 0.05 * i
        mujoco.mj_forward(model, data)
        recorder.log(
            0.01 * i,
            data,
            readings=1e-12 * (1.5 + 0.01 * np.arange(6) + 0.001 * i),
            labels=[0.0, 0.05, 0.0, 0.0],
            estimate=[0.001 * i, 0.04, 0.01, -0.02],
            force=[0.0, 0.0, 0.5 * i],
            capsules=[[0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.04], [0.3, 0.0, 0.0, 0.3, 0.2, -0.1, 0.03]],
            powder=(np.array([[0.1, 0.0, 0.04], [0.2, 0.0, 0.04]]), np.array([i >= 10, False])),
            cloth=(np.array([[0.0, 0.0, 0.05], [0.1, 0.0, 0.05 - 0.001 * i], [0.0, 0.1, 0.05]]), np.array([[0, 1, 2]])),
            scalars={"height cm": 5.0 + i},
        )


def read_back(path):
    """{entity: (static rows, sim_time rows)} and {entity: [scalar values in time order]}."""
    rows = defaultdict(lambda: [0, 0])
    values = defaultdict(list)
    for chunk in rc.RrdReader(path).stream():
        if chunk.is_static:
            rows[chunk.entity_path][0] += chunk.num_rows
            continue
        if "sim_time" not in chunk.timeline_names:
            continue
        rows[chunk.entity_path][1] += chunk.num_rows
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            times = batch.column("sim_time").to_pylist()
            scalars = [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
            values[chunk.entity_path].extend(zip(times, scalars))
    return {k: tuple(v) for k, v in rows.items()}, {k: [v for _, v in sorted(pairs)] for k, pairs in values.items()}


def last_row(path, entity):
    """{component column: value} of the latest sim_time row of `entity`."""
    chunks = [c for c in rc.RrdReader(path).stream() if c.entity_path == entity and "sim_time" in c.timeline_names]
    batch = max(chunks, key=lambda c: max(c.to_record_batch().column("sim_time").to_pylist())).to_record_batch()
    times = batch.column("sim_time").to_pylist()
    row = times.index(max(times))
    return {name.split(":")[-1]: batch.column(name).to_pylist()[row] for name in batch.schema.names if ":" in name}


def test_recording_reads_back(model, tmp_path):
    path = tmp_path / "run.rrd"
    with Recorder(path, model, sensor_site="sensor", geom_groups={0}) as recorder:
        record_frames(recorder, model, FRAMES)
        assert not path.exists()  # written only when complete
    assert path.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]  # no temporary file left
    reader = rc.RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["capsim"]
    assert len(reader.blueprints()) == 1

    rows, values = read_back(path)
    for geom in ("arm/geoms/link", "arm/geoms/block", "tool/geoms/ball", "tool/geoms/can", "tool/geoms/egg",
                 "tool/geoms/tet", "world/geoms/floor"):  # fmt: skip
        assert rows[f"/world/bodies/{geom}"][0] == 2  # pose in the body and shape, static
    assert "/world/bodies/arm/geoms/ghost" not in rows  # transparent
    assert "/world/bodies/arm/geoms/hidden" not in rows  # group 3 not asked for
    assert "/world/bodies/world" not in rows  # the world body's frame is the world's: no pose logged
    for entity in ("/world/bodies/arm", "/world/bodies/tool", "/world/sensor", "/world/sensor/electrodes",
                   "/world/limb", "/world/powder", "/world/cloth", "/force", r"/scalars/height\ cm"):  # fmt: skip
        assert rows[entity][1] == FRAMES, entity
    for i in range(6):
        assert rows[f"/readings/e{i}"] == (1, FRAMES)
    for name in LABEL_NAMES:
        assert rows[f"/labels/{name}/truth"] == (1, FRAMES)
        assert rows[f"/labels/{name}/estimate"] == (1, FRAMES)
    np.testing.assert_allclose(values["/force"], 0.5 * np.arange(FRAMES))
    np.testing.assert_allclose(values["/readings/e3"], 1e-12 * (1.53 + 0.001 * np.arange(FRAMES)), rtol=1e-12)
    np.testing.assert_allclose(values["/labels/p_y/estimate"], 0.001 * np.arange(FRAMES))
    np.testing.assert_allclose(values["/labels/p_z/truth"], 0.05)

    # the limb capsules: lengths, radii and orientation (+z of each capsule along its axis)
    limb = last_row(path, "/world/limb")
    np.testing.assert_allclose(limb["lengths"], [0.3, np.sqrt(0.05)], rtol=1e-6)
    np.testing.assert_allclose(limb["radii"], [0.04, 0.03], rtol=1e-6)
    axis = Rotation.from_quat(limb["quaternions"][1]).apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(axis, np.array([0.0, 0.2, -0.1]) / np.sqrt(0.05), atol=1e-6)

    # the powder: the first particle wiped by the last frame, the second still on the skin
    colors = last_row(path, "/world/powder")["colors"]
    assert colors[0] != colors[1]

    # the cloth: its vertices as they were in the last frame (the second one sagging)
    cloth = last_row(path, "/world/cloth")
    np.testing.assert_allclose(np.array(cloth["vertex_positions"])[1], [0.1, 0.0, 0.05 - 0.001 * (FRAMES - 1)], atol=1e-6)

    # the electrodes coloured by reading over the range seen so far: the last frame's e5 is the
    # largest reading of the run and gets the top of the colour map
    packed = last_row(path, "/world/sensor/electrodes")["colors"]
    rgb = [((c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255) for c in packed]
    assert len(set(rgb)) == 6
    assert rgb[5] == tuple(int(v) for v in (255 * np.array(colormaps["viridis"](1.0)[:3])).astype(np.uint8))


def test_exception_inside_the_block_keeps_a_complete_file(model, tmp_path):
    path = tmp_path / "crash.rrd"
    with pytest.raises(RuntimeError, match="boom"):
        with Recorder(path, model, sensor_site="sensor") as recorder:
            record_frames(recorder, model, 5)
            raise RuntimeError("boom")
    assert [p.name for p in tmp_path.iterdir()] == ["crash.rrd"]
    rows, values = read_back(path)
    assert rows["/readings/e0"] == (1, 5)
    assert rows["/log"] == (0, 1)  # the error message, at the last frame's time
    log = [c for c in rc.RrdReader(path).stream() if c.entity_path == "/log"][0].to_record_batch()
    text = [n for n in log.schema.names if n.endswith(":text")][0]
    assert log.column(text).to_pylist() == [["run stopped by RuntimeError: boom"]]


def test_log_after_close_and_close_twice(model, tmp_path):
    recorder = Recorder(tmp_path / "a.rrd", model)
    recorder.close()
    recorder.close()
    with pytest.raises(RuntimeError, match="closed"):
        recorder.log(0.0, mujoco.MjData(model))


def test_bad_input(model, tmp_path):
    with pytest.raises(ValueError, match=r"\.rrd"):
        Recorder(tmp_path / "run.txt", model)
    with pytest.raises(ValueError, match="does not exist"):
        Recorder(tmp_path / "missing" / "run.rrd", model)
    with pytest.raises(ValueError, match="no site"):
        Recorder(tmp_path / "run.rrd", model, sensor_site="nowhere")
    with pytest.raises(ValueError, match="reading_range"):
        Recorder(tmp_path / "run.rrd", model, reading_range=(1.0, 1.0))
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    data = mujoco.MjData(model)
    with Recorder(tmp_path / "run.rrd", model, sensor_site="sensor") as recorder:
        with pytest.raises(ValueError, match="readings"):
            recorder.log(0.0, data, readings=np.zeros(5))
        with pytest.raises(ValueError, match="NaN"):
            recorder.log(0.0, data, labels=[0.0, np.nan, 0.0, 0.0])
        with pytest.raises(ValueError, match="t contains NaN"):
            recorder.log(np.nan, data)
        with pytest.raises(ValueError, match="force"):
            recorder.log(0.0, data, force=[1.0, 2.0])
        with pytest.raises(ValueError, match=r"\(M, 7\)"):
            recorder.log(0.0, data, capsules=np.zeros((2, 6)))
        with pytest.raises(ValueError, match="scalar"):
            recorder.log(0.0, data, scalars={"x": float("inf")})
        with pytest.raises(ValueError, match="powder"):
            recorder.log(0.0, data, powder=(np.zeros((3, 3)), np.zeros(2, dtype=bool)))
        with pytest.raises(ValueError, match="cloth"):
            recorder.log(0.0, data, cloth=(np.zeros((3, 3)), np.array([[0, 1, 3]])))
        with pytest.raises(ValueError, match="MjData of the recorder's model"):
            recorder.log(0.0, mujoco.MjData(other))
