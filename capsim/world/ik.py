"""Inverse kinematics to convergence with mink (`solve_ik`), for any model holding the arm."""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from capsim.geometry import check_pose, pose_error
from capsim.world.robot import (
    IK_SEEDS,
    JOINT_VELOCITY_LIMITS,
    REST_POSTURE,
    SENSOR_SITE,
    arm_qpos_index,
    site_pose,
)

__all__ = ["IKResult", "MAX_IK_STEP", "SOLVER", "solve_ik"]

SOLVER = "daqp"
"""The QP solver of mink's differential IK."""

MAX_IK_STEP = 0.3
"""Largest joint change (rad) per `solve_ik` iteration; keeps the iteration in one basin."""


@dataclass(frozen=True)
class IKResult:
    """Outcome of `solve_ik`: the full qpos and the error left at the site (m, rad)."""

    q: np.ndarray
    position_error: float
    rotation_error: float
    converged: bool


def _wrap_unlimited_hinges(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """q with every unlimited (continuous) hinge wrapped into [-pi, pi)."""
    q = q.copy()
    hinges = (model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE) & ~model.jnt_limited.astype(bool)
    index = model.jnt_qposadr[hinges]
    q[index] = (q[index] + np.pi) % (2.0 * np.pi) - np.pi
    return q


def solve_ik(
    model: mujoco.MjModel,
    target: np.ndarray,
    q0: np.ndarray | None = None,
    *,
    site: str = SENSOR_SITE,
    position_tolerance: float = 1e-4,
    rotation_tolerance: float = 1e-3,
    max_iterations: int = 60,
) -> IKResult:
    """Inverse kinematics to convergence: joint positions that put `site` at `target` (4x4).

    Starts from q0 (a full qpos; default qpos0 with the arm at REST_POSTURE), then from each
    of IK_SEEDS, and returns the first solution within tolerance or else the closest one found
    (converged=False). Joint limits are respected; collisions are not considered. Continuous
    joints are returned wrapped into [-pi, pi).
    """
    target = check_pose(target)
    arm = arm_qpos_index(model)
    if q0 is None:
        q0 = model.qpos0.copy()
        q0[arm] = REST_POSTURE
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (model.nq,) or not np.all(np.isfinite(q0)):
        raise ValueError(f"q0 must be {model.nq} finite numbers, got shape {q0.shape}")
    starts = [q0]
    for seed in IK_SEEDS:
        start = q0.copy()
        start[arm] = seed
        starts.append(start)

    configuration = mink.Configuration(model)
    site_id = model.site(site).id
    task = mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=0.5)
    task.set_target(mink.SE3.from_matrix(target))
    posture = mink.PostureTask(model, cost=1e-3)
    limits = [
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, {name: MAX_IK_STEP for name in JOINT_VELOCITY_LIMITS}),
    ]
    best: IKResult | None = None
    for start in starts:
        configuration.update(start)
        posture.set_target(start)
        for _ in range(max_iterations):
            errors = pose_error(site_pose(configuration.data, site_id), target)
            if errors[0] < position_tolerance and errors[1] < rotation_tolerance:
                break
            velocity = mink.solve_ik(configuration, [task, posture], 1.0, SOLVER, damping=1e-6, limits=limits)
            configuration.integrate_inplace(velocity, 1.0)
        errors = pose_error(site_pose(configuration.data, site_id), target)
        converged = errors[0] < position_tolerance and errors[1] < rotation_tolerance
        result = IKResult(_wrap_unlimited_hinges(model, configuration.q), *errors, converged)
        if converged:
            return result
        if best is None or errors[0] + 0.1 * errors[1] < best.position_error + 0.1 * best.rotation_error:
            best = result
    assert best is not None
    return best
