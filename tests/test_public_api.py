"""The public API of the design notes: lazy re-exports of the top-level package."""

import subprocess
import sys

import numpy as np
import pytest
import trimesh

import capsim
from capsim.constants import WINDOW


def test_import_capsim_stays_light():
    code = ("import sys, capsim; heavy = [m for m in ('mujoco', 'torch', 'gymnasium', 'scipy', 'trimesh', 'numpy') "
            "if m in sys.modules]; print(','.join(heavy))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""


def test_capacitance_matrix_of_an_isolated_sphere():
    radius = 0.05
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    matrix = capsim.capacitance_matrix([sphere])
    exact = 4 * np.pi * 8.8541878128e-12 * radius
    assert matrix.shape == (1, 1)
    assert matrix[0, 0] == pytest.approx(exact, rel=0.01)


def test_sensor_is_the_papers_sensor():
    sensor = capsim.Sensor()
    assert len(sensor.electrodes()) == 6
    free_space = sensor.capacitance(np.zeros((0, 7)))
    assert free_space.shape == (6,) and np.all(free_space > 0)


def test_load_dataset_reads_a_collection(tmp_path):
    from capsim import collect

    assert collect.main(["--out", str(tmp_path / "data"), "--iterations", "1", "--locations", "forearm"]) == 0
    data = capsim.load_dataset(tmp_path / "data")
    assert data.windows.shape[1:] == (WINDOW, 6) and data.labels.shape == (len(data.windows), 4)
    assert data.meta["sensor"]["cover"] == "gown"


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Sensr'"):
        capsim.Sensr  # noqa: B018
    assert {"Sensor", "capacitance_matrix", "load_dataset"} <= set(dir(capsim))
