"""Gymnasium environments of the contour-following tasks (registered by `import capsim`).

======================= =====================================================================
capsim/Dressing-v0      the gown sleeve over the arm (pose dressing), hand -> shoulder,
                        y_desired = (0, 5 cm, 0, 0), 10 N force stop
capsim/Bathing-v0       the wet washcloth over the leg (pose bathing_leg), thigh -> towards
                        the ankle (`capsim.world.scene.TRAVERSALS`), y_desired = (0, 1 cm, 0, 0),
                        20 N force stop
======================= =====================================================================

Both wrap `capsim.loop.follow.Follower`: each step is one 10 Hz control period in which the end
effector takes the action and advances 2 cm/s along its own x axis, with the sensor read at
100 Hz. `reset` builds the scene for `person` (default participant1) with the `motion` kind
(dressing only: static, vertical or lateral; seeded by the reset seed) and holds the start for
one window.

Observation: Box(0, 65535, (50, 6), float32)

=========== ================================================================================
index       the Teensy counts of the last 50 samples (0.5 s at 100 Hz), oldest first, of the
            six electrodes in `capsim.sensing.sensor` order (row-major)
=========== ================================================================================

Action: Box(-ACTION_LIMIT, ACTION_LIMIT, (4,), float32), one step per control period in the
sensor frame (the Algorithm 2 step at y_hat = 0; `capsim.loop.follow` module docstring)

=== ========== ======= ==========================================================
 0  u_y        +-3 cm  sideways translation (sensor y)
 1  u_z        +-3 cm  translation along the sensor normal (z, away from the limb)
 2  u_theta_y  +-0.2   pitch (rad) about the sensor y axis
 3  u_theta_z  +-0.2   yaw (rad) about the sensor z axis
=== ========== ======= ==========================================================

Reward per step: progress - tracking - force, where progress = 10 * the advance along the
limb's traversal (m; 0.02 per step at the nominal speed), tracking = |p_y - y_desired_y| +
|p_z - y_desired_z| (m) + 0.1 (|theta_y| + |theta_z|) (rad) from the true label, and force =
0.01 * the largest force magnitude of the step above 5 N (dressing) or 10 N (bathing). A force
stop also costs FORCE_STOP_PENALTY.

Termination: the end of the limb, a force stop, the back-off from a detected sensor fault
("fault"), or (dressing) the sleeve snagging or slipping off (`capsim.evaluate`). Truncation: the
follower's time limit (twice the nominal traverse). `info` holds the true label, the force (N),
the progress (m), the stop reason, whether the sensor-fault monitor has flagged a fault and the
fault events so far.

Faults (`capsim.loop.faults`): `gymnasium.make(..., faults=["dropout:electrode=1,at=5"])` injects them
in every episode; `reset(options={"faults": [...]})` replaces them for one episode (an empty list
for none). Once the monitor flags a fault, the follower ignores the actions and backs off.

The sensor defaults to `capsim.sensing.sensor.Sensor` with the task's cover; pass `sensor=` (any object
with `capacitance(capsules) -> (..., 6)` farads) to use another model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from capsim import register_envs
from capsim.constants import WINDOW
from capsim.loop.faults import parse_faults
from capsim.loop.follow import Follower, SensorModel
from capsim.loop.trial import SCENARIOS, Sleeve, check_sensor
from capsim.sensing.sensor import Sensor
from capsim.world import human
from capsim.world import scene as scenes
from capsim.world.powder import Powder

__all__ = ["ACTION_LIMIT", "FORCE_STOP_PENALTY", "ContourEnv", "run_episode"]

ACTION_LIMIT = np.array([0.03, 0.03, 0.2, 0.2], dtype=np.float32)
"""Bounds of the action (m, m, rad, rad) per control period."""
FORCE_STOP_PENALTY = 10.0
_SCENARIO = {"dressing": {"static": "dressing-static", "vertical": "dressing-vertical", "lateral": "dressing-lateral"},
             "bathing": {"static": "bathing-leg"}}


class ContourEnv(gym.Env):
    """Contour following along a limb with the capacitive sensor (module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "dressing", person: str = "participant1", motion: str = "static",
                 sensor: SensorModel | None = None, faults: Sequence[str] = ()):
        if task not in _SCENARIO or motion not in _SCENARIO[task]:
            raise ValueError(f"no {task!r} task with {motion!r} motion; expected dressing with "
                             f"{', '.join(_SCENARIO['dressing'])} or bathing with static")
        human.get_person(person)
        self.scenario = SCENARIOS[_SCENARIO[task][motion]]
        self.person = person
        self.sensor = Sensor(cover=self.scenario.cover) if sensor is None else sensor
        check_sensor(self.sensor)
        self.observation_space = spaces.Box(0.0, 65535.0, (WINDOW, 6), np.float32)
        self.action_space = spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, dtype=np.float32)
        self.faults = parse_faults(faults)
        self._follower: Follower | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        trial_seed = int(self.np_random.integers(0, 2**31 - 1))
        scenario = self.scenario
        motion = None if scenario.motion == "static" else human.Motion(scenario.motion, seed=trial_seed)
        scene = scenes.build_scene(self.person, scenario.pose, motion=motion, start_height=scenario.start_height)
        faults = parse_faults((options or {}).get("faults", self.faults))
        self._follower = Follower(scene, self.sensor, force_threshold=scenario.force_threshold, seed=trial_seed,
                                  faults=faults, retreat=scenario.retreat)
        self._powder = Powder(scene) if scenario.task == "bathing" else None
        self._sleeve = Sleeve() if scenario.task == "dressing" else None
        self._follower.start()
        if self._powder is not None:
            self._powder.update(scene)
        self._progress = self._follower.progress()
        return self._observation(), self._info(None)

    def step(self, action):
        if self._follower is None:
            raise RuntimeError("call reset() before step()")
        follower, scene = self._follower, self._follower.scene
        action = np.clip(np.asarray(action, dtype=float), -ACTION_LIMIT, ACTION_LIMIT)
        follower.act(action)
        stop = follower.stop_reason
        if self._powder is not None:
            self._powder.update(scene)
        elif self._sleeve.update(scene) is not None:
            stop = self._sleeve.failure
        progress = follower.progress()
        label = follower.labels[-1]
        desired = self.scenario.desired
        tracking = abs(label[0] - desired[0]) + abs(label[1] - desired[1]) + 0.1 * np.abs(label[2:]).sum()
        force = np.linalg.norm(np.array(follower.forces[-10:]), axis=1).max()
        allowed = 5.0 if self.scenario.task == "dressing" else 10.0
        reward = 10.0 * (progress - self._progress) - tracking - 0.01 * max(force - allowed, 0.0)
        if stop == "force":
            reward -= FORCE_STOP_PENALTY
        self._progress = progress
        terminated = stop in ("end", "force", "fault", "snag", "slipped off")
        truncated = stop == "time"
        return self._observation(), float(reward), terminated, truncated, self._info(stop)

    def _observation(self) -> np.ndarray:
        return self._follower.window.astype(np.float32)

    def _info(self, stop: str | None) -> dict:
        follower = self._follower
        info = {
            "label": follower.label(),
            "force": float(np.linalg.norm(follower.forces[-1])),
            "progress": follower.progress(),
            "stop": stop,
            "fault_detected": follower.detection is not None,
            "events": [text for _, text in follower.events],
        }
        if self._powder is not None:
            info["powder_remaining"] = self._powder.remaining
        return info


def run_episode(env: gym.Env, policy, seed: int) -> tuple[int, float, dict]:
    """Reset `env` with `seed` and step it with `policy(observation, info) -> action` until the
    episode ends; returns (steps, total reward, last info)."""
    observation, info = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        observation, reward, terminated, truncated, info = env.step(policy(observation, info))
        total, steps, done = total + reward, steps + 1, terminated or truncated
    return steps, total, info


register_envs()  # the ids of `capsim.ENVIRONMENTS`, if `import capsim` has not registered them yet
