"""Gymnasium environments of the contour-following tasks (registered by `import capsim`).

======================= =====================================================================
capsim/Dressing-v0      the gown sleeve over the arm (scenario dressing-static, or
                        dressing-vertical / dressing-lateral with `motion=`), hand -> shoulder
capsim/Bathing-v0       the wet washcloth over the leg (scenario bathing-leg), thigh ->
                        towards the ankle (`capsim.world.traversal.TRAVERSALS`)
======================= =====================================================================

An episode is the task's (`capsim.loop.task`: y_desired, force stop, retreat, press limit,
start height, the sleeve or the washcloth and powder, the success rule), built as
`capsim.loop.trial.run_trial` builds a trial's, in the `world=` given (default
`capsim.loop.task.World()`: the motion, the readout, the arm's gains, the wipe pressure...).
Each step is one 10 Hz control period in which the end effector takes the action and advances
2 cm/s along its own x axis, with the sensor read at 100 Hz. `reset` builds the scene for
`person` (default participant1) with the `motion` kind (dressing only: static, vertical or
lateral) and holds the start for one window.

Seeds. `reset(seed=s)` runs trial 0 of `run_trial(scenario, person, 0, ..., seed=s)`: the same
motion and readout noise (`capsim.loop.trial.trial_seed(s, scenario, person, 0)`); each later
`reset()` without a seed the next trial (1, 2, ...) of the same s, as `evaluate --seed s` numbers
them. A first `reset()` without a seed draws s from the env's `np_random`. `run_seed` and
`trial` say which episode is running. Driven with the actions and estimates of the paper's
policy (`step(action, estimate)`), an episode is that trial: the same stop, success and forces.

Options (keyword arguments of `gymnasium.make` or `ContourEnv`):

=================== ============== ============================================================
option              default        meaning
=================== ============== ============================================================
motion              "static"       dressing: static, vertical or lateral
person              "participant1" one of `capsim.world.human.PERSON_NAMES`
world               World()        the world's parameters (`capsim.loop.task.World`)
sensor              None           any object with `capacitance(capsules) -> (..., 6)` farads;
                                   None: `capsim.sensing.sensor.Sensor` with the task's cover
faults              ()             injected in every episode (`capsim.loop.faults`), e.g.
                                   ["dropout:electrode=1,at=5"]; `reset(options={"faults":
                                   [...]})` replaces them for one episode ([] for none)
time_limit          None           seconds of the traverse before truncation; None: the
                                   follower's (twice the nominal traverse)
flat_observation    False          the observation as a flat vector (300,) instead of (50, 6)
normalized_actions  False          the action box is [-1, 1]^4, scaled by ACTION_LIMIT
=================== ============== ============================================================

Observation: Box(0, 65535, (50, 6), float32), or (300,) with `flat_observation` (row-major:
index 6 i + j is sample i, electrode j)

=========== ================================================================================
index       the Teensy counts of the last 50 samples (0.5 s at 100 Hz), oldest first, of the
            six electrodes in `capsim.sensing.sensor` order (row-major)
=========== ================================================================================

Action: Box(-ACTION_LIMIT, ACTION_LIMIT, (4,), float32), or with `normalized_actions`
Box(-1, 1, (4,), float32) and u = ACTION_LIMIT * a; one step per control period in the sensor
frame (the Algorithm 2 step, at y_hat = 0 unless `step` is given the estimate;
`capsim.loop.follow` module docstring). Actions outside the box are clipped to it; one of another
shape or not finite is a ValueError.

=== ========== ============== ======= ==========================================================
 i  u          ACTION_LIMIT   a = 1   meaning
=== ========== ============== ======= ==========================================================
 0  u_y        0.03 m         +3 cm   sideways translation (sensor y)
 1  u_z        0.03 m         +3 cm   translation along the sensor normal (z, away from the limb)
 2  u_theta_y  0.2 rad        +0.2    pitch (rad) about the sensor y axis
 3  u_theta_z  0.2 rad        +0.2    yaw (rad) about the sensor z axis
=== ========== ============== ======= ==========================================================

Reward per step (`capsim.loop.task.Task.reward`): progress - tracking - force, where progress =
10 * the advance along the limb's traversal (m; 0.02 per step at the nominal speed), tracking =
|p_y - y_desired_y| + |p_z - y_desired_z| (m) + 0.1 (|theta_y| + |theta_z|) (rad) from the true
label, and force = 0.01 * the largest force magnitude of the step above 5 N (dressing) or 10 N
(bathing). A force stop also costs `capsim.loop.task.FORCE_STOP_PENALTY` (10).

Termination: the end of the limb, a force stop, the back-off from a detected sensor fault
("fault"), or (dressing) the sleeve snagging or slipping off before any force stop
(`capsim.loop.task`). Truncation: the time limit. `info` holds the true label, the force (N),
the progress (m), the stop reason, the success (None until the episode ends, then the task's
rule), whether the sensor-fault monitor has flagged a fault and the fault events so far; bathing
adds the powder particles remaining. Once the monitor flags a fault, the follower ignores the
actions and backs off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from capsim import register_envs
from capsim.constants import N_CHANNELS, WINDOW
from capsim.loop.faults import parse_faults
from capsim.loop.follow import SensorModel
from capsim.loop.task import Episode, World
from capsim.loop.trial import SCENARIOS, check_sensor, trial_seed
from capsim.sensing.sensor import Sensor
from capsim.world import human

__all__ = ["ACTION_LIMIT", "ContourEnv", "run_episode"]

ACTION_LIMIT = np.array([0.03, 0.03, 0.2, 0.2], dtype=np.float32)
"""Bounds of the action (m, m, rad, rad) per control period."""


class ContourEnv(gym.Env):
    """Contour following along a limb with the capacitive sensor (module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, task: str = "dressing", person: str = "participant1", motion: str = "static",
                 sensor: SensorModel | None = None, faults: Sequence[str] = (), world: World | None = None,
                 time_limit: float | None = None, flat_observation: bool = False, normalized_actions: bool = False):
        matches = [s for s in SCENARIOS.values() if s.task.name == task and s.motion == motion]
        if not matches:
            motions: dict[str, dict[str, None]] = {}  # the motions of each task, in order
            for s in SCENARIOS.values():
                motions.setdefault(s.task.name, {})[s.motion] = None
            expected = " or ".join(f"{name} with {', '.join(kinds)}" for name, kinds in motions.items())
            raise ValueError(f"no {task!r} task with {motion!r} motion; expected {expected}")
        if time_limit is not None and not (isinstance(time_limit, (int, float)) and math.isfinite(time_limit) and time_limit > 0):
            raise ValueError(f"time_limit must be a positive number of seconds or None, got {time_limit!r}")
        human.get_person(person)
        self.scenario = matches[0]
        self.person = person
        self.world = World() if world is None else world
        self.time_limit = time_limit
        self.sensor = Sensor(cover=self.scenario.task.cover) if sensor is None else sensor
        check_sensor(self.sensor)
        self.flat_observation = bool(flat_observation)
        self.normalized_actions = bool(normalized_actions)
        shape = (WINDOW * N_CHANNELS,) if self.flat_observation else (WINDOW, N_CHANNELS)
        self.observation_space = spaces.Box(0.0, 65535.0, shape, np.float32)
        self.action_space = (spaces.Box(-1.0, 1.0, (4,), np.float32) if self.normalized_actions
                             else spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, dtype=np.float32))
        self.faults = parse_faults(faults)
        self.episode: Episode | None = None
        """The running episode (`capsim.loop.task.Episode`), None before the first reset."""
        self.run_seed: int | None = None
        """The seed s of the trials the episodes are (module docstring)."""
        self.trial = 0
        """The trial number of the running episode under `run_seed`."""
        self._progress = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        faults = parse_faults((options or {}).get("faults", self.faults))
        if seed is not None:
            self.run_seed, self.trial = int(seed), 0
        elif self.run_seed is None:
            self.run_seed, self.trial = int(self.np_random.integers(0, 2**31 - 1)), 0
        else:
            self.trial += 1
        scenario = self.scenario
        self.episode = scenario.task.episode(
            self.person, scenario.posture, scenario.motion, sensor=self.sensor, world=self.world, faults=faults,
            seed=trial_seed(self.run_seed, scenario.name, self.person, self.trial), time_limit=self.time_limit)
        self.episode.start()
        self._progress = self.episode.follower.progress()
        return self._observation(), self._info(None)

    def step(self, action, estimate: np.ndarray | None = None):
        """One control period with `action` (module docstring). `estimate` is the y_hat (4,) the
        action was computed at, as Algorithm 2 computes it (the step is L(y_hat)^-1 L(y_hat + u) and
        the sensor-fault monitor checks y_hat, as in a trial); None: y_hat = 0, a plain step of the
        sensor frame."""
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        episode = self.episode
        if estimate is not None:
            estimate = np.asarray(estimate, dtype=float)
            if estimate.shape != (4,):
                raise ValueError(f"an estimate has shape (4,) (p_y, p_z, theta_y, theta_z), got shape {estimate.shape}")
        episode.step(self._command(action), estimate)
        stop = episode.stop
        progress = episode.follower.progress()
        reward = episode.task.reward(episode, progress - self._progress)
        self._progress = progress
        terminated = stop is not None and stop != "time"
        return self._observation(), reward, terminated, stop == "time", self._info(stop)

    def _command(self, action) -> np.ndarray:
        """The step u (m, m, rad, rad) an action asks for: checked, clipped to the box, scaled."""
        a = np.asarray(action, dtype=float)
        if a.shape != (4,):
            raise ValueError(f"an action has shape (4,) (u_y, u_z, u_theta_y, u_theta_z), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"an action is 4 finite numbers, got {a}")
        if self.normalized_actions:
            return np.clip(a, -1.0, 1.0) * ACTION_LIMIT
        return np.clip(a, -ACTION_LIMIT, ACTION_LIMIT)

    def _observation(self) -> np.ndarray:
        window = self.episode.observation.astype(np.float32)
        return window.reshape(-1) if self.flat_observation else window

    def _info(self, stop: str | None) -> dict:
        episode = self.episode
        follower = episode.follower
        return {
            "label": follower.label(),
            "force": float(np.linalg.norm(follower.forces[-1])),
            "progress": self._progress,
            "stop": stop,
            "success": None if stop is None else episode.success(),
            "fault_detected": follower.detection is not None,
            "events": [text for _, text in follower.events],
            **episode.task.info(episode),
        }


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
