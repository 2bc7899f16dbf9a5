"""Recording of simulated runs as rerun `.rrd` files, one file per run.

A `Recorder` takes any `mujoco.MjModel` and draws its geoms; per frame it logs the body poses
from an `mujoco.MjData`, and optionally the sensor's six readings (which also colour the
electrodes), the true and estimated labels, the contact force, the limb capsules and any extra
named scalars. Time is the timeline "sim_time" (simulated seconds).

Entity paths:

==================================== =========================================================
world/bodies/<body>                  body pose (per frame); its geoms below it (static)
world/bodies/<body>/geoms/<geom>     geom shape in the body frame (static)
world/sensor                         pose of the sensor site (per frame)
world/sensor/electrodes              the six electrodes, coloured by reading
world/limb                           limb capsules, world frame
world/powder                         powder particles (bathing): blue while on the skin, pale once wiped
world/cloth                          the washcloth (bathing): its flex as a triangle mesh, per frame
readings/e0 ... readings/e5          the readings of electrodes 0-5 (capsim.sensing.sensor's order), as given
labels/<name>/truth, .../estimate    p_y, p_z (m), theta_y, theta_z (rad)
force                                force magnitude (N)
scalars/<name>                       extra named scalars
log                                  text messages (e.g. why a run stopped)
==================================== =========================================================

Files are written atomically: the recording goes to a hidden temporary file beside `path` and
is moved to `path` once complete (rerun stream disconnected), so `path` never holds a
half-written file. Leaving the `with` block through an exception still completes the file, with
the exception's message as a last entry under "log"; a process that dies before `close` leaves
only the temporary file.
"""

from __future__ import annotations

import math
import os
import tempfile
import uuid
from collections.abc import Collection, Mapping
from pathlib import Path
from types import TracebackType

import matplotlib
import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from capsim.constants import LABEL_NAMES
from capsim.sensing.layout import ELECTRODE_SIZE, electrode_centers

__all__ = ["Recorder"]

ELECTRODE_CENTERS = electrode_centers()  # sensor frame, row-major: readings/e<i> is electrode i
ELECTRODE_THICKNESS = 0.001  # drawn thickness of the copper (m)

_TRUTH_COLOR = (40, 40, 40)
_ESTIMATE_COLOR = (230, 90, 30)
_LIMB_COLOR = (230, 190, 160, 200)
_POWDER_COLOR = (30, 90, 230)
_WIPED_COLOR = (225, 230, 240)
_POWDER_RADIUS = 0.002  # drawn radius of a particle (m)
_CLOTH_COLOR = (240, 240, 250, 255)
_IDLE_ELECTRODE_COLOR = (184, 115, 51)  # copper


def _rgba(rgba: np.ndarray) -> tuple[int, ...]:
    return tuple(int(v) for v in np.round(255 * np.clip(rgba, 0.0, 1.0)))


def _xyzw(wxyz: np.ndarray) -> rr.Quaternion:
    return rr.Quaternion(xyzw=[wxyz[1], wxyz[2], wxyz[3], wxyz[0]])


def _z_to(direction: np.ndarray) -> rr.Quaternion:
    """The rotation of +z onto the unit vector `direction` (`mujoco.mju_quatZ2Vec`)."""
    wxyz = np.empty(4)
    mujoco.mju_quatZ2Vec(wxyz, np.asarray(direction, dtype=float))
    return _xyzw(wxyz)


def _vector(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return array


def _optional_vector(value: object, shape: tuple[int, ...], name: str) -> np.ndarray | None:
    return None if value is None else _vector(value, shape, name)


class Recorder:
    """One rerun recording of a MuJoCo run, written to `path` (a `.rrd` file) at `close`.

    Arguments:
        path: the `.rrd` file to write; its folder must exist; an existing file is replaced.
        model: the MuJoCo model whose geoms are drawn.
        sensor_site: name of the site at the sensor frame; draws the six electrodes there.
        reading_range: (low, high) readings mapped to the ends of the colour map; by default
            the range of all readings logged so far.
        geom_groups: draw only geoms in these MuJoCo geom groups (default: all); geoms with
            zero alpha are never drawn.
        application_id: the rerun application id.

    Use as a context manager (`with Recorder(...) as rec: rec.log(...)`) or call `close()`.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        model: mujoco.MjModel,
        *,
        sensor_site: str | None = None,
        reading_range: tuple[float, float] | None = None,
        geom_groups: Collection[int] | None = None,
        application_id: str = "capsim",
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"recording path must end in .rrd, got {str(self.path)!r}")
        if not self.path.parent.is_dir():
            raise ValueError(f"folder for the recording does not exist: {str(self.path.parent)!r}")
        if not isinstance(model, mujoco.MjModel):
            raise ValueError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        self.model = model
        self._site = -1
        if sensor_site is not None:
            self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, sensor_site)
            if self._site < 0:
                raise ValueError(f"model has no site named {sensor_site!r}")
        if reading_range is not None:
            low, high = (float(v) for v in reading_range)
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"reading_range must be finite (low, high) with low < high, got {reading_range!r}")
        self._reading_range = reading_range
        self._seen_range = (math.inf, -math.inf)
        self._colormap = matplotlib.colormaps["viridis"]

        handle, temporary = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent)
        os.close(handle)
        self._temporary = Path(temporary)
        self._stream = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
        self._stream.save(self._temporary, default_blueprint=self.blueprint())
        self._closed = False
        self._bodies = self._log_geoms(geom_groups)
        self._log_static()

    # ------------------------------------------------------------------ setup

    @staticmethod
    def blueprint() -> rrb.Blueprint:
        """The default layout: the 3D scene beside readings, the four labels and force/scalars."""
        labels = [rrb.TimeSeriesView(name=name, origin=f"labels/{name}") for name in LABEL_NAMES]
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(name="scene", origin="world"),
                rrb.Vertical(
                    rrb.TimeSeriesView(name="readings", origin="readings"),
                    rrb.Grid(*labels),
                    rrb.Tabs(
                        rrb.TimeSeriesView(name="force", origin="force"),
                        rrb.TimeSeriesView(name="scalars", origin="scalars"),
                        rrb.TextLogView(name="log", origin="log"),
                    ),
                    row_shares=[1, 2, 1],
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )

    def _log_geoms(self, geom_groups: Collection[int] | None) -> list[tuple[int, str]]:
        """Log every drawable geom as a static shape under its body; return the moving bodies
        drawn (all but the world body, whose frame is the world's) with their entity paths."""
        m = self.model
        drawn: dict[int, str] = {}
        for g in range(m.ngeom):
            if geom_groups is not None and int(m.geom_group[g]) not in geom_groups:
                continue
            rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
            shape = self._shape(g, _rgba(rgba)) if rgba[3] > 0 else None
            if shape is None:
                continue
            body = int(m.geom_bodyid[g])
            if body not in drawn:
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body) or f"body_{body}"
                drawn[body] = f"world/bodies/{rr.escape_entity_path_part(name)}"
            geom = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}"
            entity = f"{drawn[body]}/geoms/{rr.escape_entity_path_part(geom)}"
            pose = rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g]))
            self._stream.log(entity, pose, static=True)
            self._stream.log(entity, shape, static=True)
        return sorted((body, entity) for body, entity in drawn.items() if body != 0)

    def _shape(self, g: int, color: tuple[int, ...]) -> rr.AsComponents | None:
        """The rerun primitive of geom `g` in its own frame (None for types not drawn: hfield, sdf)."""
        m, kind, size = self.model, self.model.geom_type[g], self.model.geom_size[g]
        solid = rr.components.FillMode.Solid
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode=solid)
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            extent = float(m.stat.extent)
            half = [size[0] or extent, size[1] or extent, 0.0]
            return rr.Boxes3D(half_sizes=[half], colors=[color], fill_mode=solid)
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode=solid)
        if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode=solid)
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            return rr.Capsules3D(
                lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[color], fill_mode=solid
            )
        if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode=solid)
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = m.geom_dataid[g]
            v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
            return rr.Mesh3D(
                vertex_positions=m.mesh_vert[v0 : v0 + nv],
                triangle_indices=m.mesh_face[f0 : f0 + nf],
                albedo_factor=color,
            )
        return None

    def _log_static(self) -> None:
        log = self._stream.log
        for i in range(len(ELECTRODE_CENTERS)):
            log(f"readings/e{i}", rr.SeriesLines(names=f"e{i}"), static=True)
        for name in LABEL_NAMES:
            log(f"labels/{name}/truth", rr.SeriesLines(names="truth", colors=_TRUTH_COLOR), static=True)
            log(f"labels/{name}/estimate", rr.SeriesLines(names="estimate", colors=_ESTIMATE_COLOR), static=True)
        log("force", rr.SeriesLines(names="|F| (N)"), static=True)

    def _log_electrodes(self, colors: object) -> None:
        half = 0.5 * np.array([ELECTRODE_SIZE, ELECTRODE_SIZE, ELECTRODE_THICKNESS])
        self._stream.log(
            "world/sensor/electrodes",
            rr.Boxes3D(
                centers=ELECTRODE_CENTERS,
                half_sizes=np.tile(half, (len(ELECTRODE_CENTERS), 1)),
                colors=colors,
                fill_mode=rr.components.FillMode.Solid,
            ),
        )

    # ------------------------------------------------------------------ per frame

    def log(
        self,
        t: float,
        data: mujoco.MjData,
        *,
        readings: np.ndarray | None = None,
        labels: np.ndarray | None = None,
        estimate: np.ndarray | None = None,
        force: np.ndarray | float | None = None,
        capsules: np.ndarray | None = None,
        powder: tuple[np.ndarray, np.ndarray] | None = None,
        cloth: tuple[np.ndarray, np.ndarray] | None = None,
        scalars: Mapping[str, float] | None = None,
    ) -> None:
        """Log one frame at simulated time `t` (s).

        `data` gives the body and site poses (kinematics must be current, e.g. after
        `mj_forward` or `mj_step`); `readings` (6,) in the caller's unit; `labels` and
        `estimate` (4,) as (p_y, p_z, theta_y, theta_z); `force` a vector (3,) or a magnitude (N);
        `capsules` (M, 7) limb capsules in the world frame; `powder` (positions (N, 3) in the
        world frame, wiped (N,) booleans); `cloth` (vertex positions (V, 3) in the world frame,
        triangles (M, 3) as vertex indices); `scalars` extra named values.
        """
        if self._closed:
            raise RuntimeError(f"recording {str(self.path)!r} is closed")
        t = float(_vector(t, (), "t"))
        sizes = (self.model.nbody, self.model.nsite)
        if not isinstance(data, mujoco.MjData) or (data.model.nbody, data.model.nsite) != sizes:
            raise ValueError("data must be a mujoco.MjData of the recorder's model")
        readings = _optional_vector(readings, (len(ELECTRODE_CENTERS),), "readings")
        labels = _optional_vector(labels, (4,), "labels")
        estimate = _optional_vector(estimate, (4,), "estimate")
        if force is not None:
            force = float(np.linalg.norm(_vector(force, () if np.ndim(force) == 0 else (3,), "force")))
        if capsules is not None:
            capsules = np.asarray(capsules, dtype=float)
            if capsules.ndim != 2 or capsules.shape[1] != 7:
                raise ValueError(f"capsules must have shape (M, 7), got {capsules.shape}")
            _vector(capsules, capsules.shape, "capsules")
        if powder is not None:
            positions, wiped = np.asarray(powder[0], dtype=float), np.asarray(powder[1], dtype=bool)
            if positions.ndim != 2 or positions.shape[1] != 3 or wiped.shape != (len(positions),):
                raise ValueError(f"powder must be positions (N, 3) and wiped (N,), got {positions.shape}, {wiped.shape}")
            _vector(positions, positions.shape, "powder positions")
        if cloth is not None:
            vertices, triangles = np.asarray(cloth[0], dtype=float), np.asarray(cloth[1])
            if vertices.ndim != 2 or vertices.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3 or (
                    triangles.size and not (0 <= triangles.min() and triangles.max() < len(vertices))):
                raise ValueError(f"cloth must be vertices (V, 3) and triangles (M, 3) of them, got {vertices.shape}, "
                                 f"{triangles.shape}")
            _vector(vertices, vertices.shape, "cloth vertices")
        scalar_values = {}
        for name, value in (scalars or {}).items():
            if not (isinstance(name, str) and name):
                raise ValueError(f"scalar names must be non-empty strings, got {name!r}")
            scalar_values[name] = float(_vector(value, (), f"scalar {name!r}"))

        stream = self._stream
        stream.set_time("sim_time", duration=t)
        for body, entity in self._bodies:
            stream.log(entity, rr.Transform3D(translation=data.xpos[body], mat3x3=data.xmat[body].reshape(3, 3)))
        if self._site >= 0:
            site_pose = rr.Transform3D(
                translation=data.site_xpos[self._site], mat3x3=data.site_xmat[self._site].reshape(3, 3)
            )
            stream.log("world/sensor", site_pose)
            self._log_electrodes(_IDLE_ELECTRODE_COLOR if readings is None else self._reading_colors(readings))
        if readings is not None:
            for i, value in enumerate(readings):
                stream.log(f"readings/e{i}", rr.Scalars(value))
        for values, series in ((labels, "truth"), (estimate, "estimate")):
            if values is not None:
                for name, value in zip(LABEL_NAMES, values):
                    stream.log(f"labels/{name}/{series}", rr.Scalars(value))
        if force is not None:
            stream.log("force", rr.Scalars(force))
        if capsules is not None:
            self._log_capsules(capsules)
        if powder is not None:
            colors = np.where(wiped[:, None], _WIPED_COLOR, _POWDER_COLOR).astype(np.uint8)
            stream.log("world/powder", rr.Points3D(positions, colors=colors, radii=_POWDER_RADIUS))
        if cloth is not None:
            stream.log("world/cloth", rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles,
                                                albedo_factor=_CLOTH_COLOR))
        for name, value in scalar_values.items():
            stream.log(f"scalars/{rr.escape_entity_path_part(name)}", rr.Scalars(value))

    def _reading_colors(self, readings: np.ndarray) -> np.ndarray:
        if self._reading_range is None:
            low, high = self._seen_range
            self._seen_range = low, high = min(low, float(readings.min())), max(high, float(readings.max()))
        else:
            low, high = self._reading_range
        level = np.full(len(readings), 0.5) if high <= low else np.clip((readings - low) / (high - low), 0.0, 1.0)
        return (255 * self._colormap(level)).astype(np.uint8)

    def _log_capsules(self, capsules: np.ndarray) -> None:
        axes = capsules[:, 3:6] - capsules[:, :3]
        lengths = np.linalg.norm(axes, axis=1)
        directions = np.where(lengths[:, None] > 0, axes / np.maximum(lengths, 1e-300)[:, None], [0.0, 0.0, 1.0])
        self._stream.log(
            "world/limb",
            rr.Capsules3D(
                lengths=lengths,
                radii=capsules[:, 6],
                translations=capsules[:, :3],
                quaternions=[_z_to(d) for d in directions],
                colors=[_LIMB_COLOR],
                fill_mode=rr.components.FillMode.Solid,
            ),
        )

    def message(self, text: str, level: str = "INFO") -> None:
        """Log a text message under "log" at the time of the last frame."""
        if self._closed:
            raise RuntimeError(f"recording {str(self.path)!r} is closed")
        self._stream.log("log", rr.TextLog(text, level=level))

    # ------------------------------------------------------------------ closing

    def close(self) -> None:
        """Finish the recording and move it to `path`; calling it again does nothing."""
        if self._closed:
            return
        self._closed = True
        self._stream.disconnect()
        os.replace(self._temporary, self.path)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        if error is not None and not self._closed:
            self.message(f"run stopped by {kind.__name__}: {error}", level="ERROR")
        self.close()
