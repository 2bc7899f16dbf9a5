"""The gymnasium environments: registration, the env checker, determinism, termination."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import capsim.loop.envs  # noqa: F401  (registers the environments)
from capsim.sensing.sensor import Sensor


@pytest.mark.parametrize("env_id", ["capsim/Dressing-v0", "capsim/Bathing-v0"])
def test_env_checker_passes(env_id):
    # The wet-cloth fast path may be missing; the gown model stands in for the bathing sensor.
    env = gym.make(env_id, sensor=Sensor(cover="gown"))
    check_env(env.unwrapped)
    observation, info = env.reset(seed=3)
    assert observation.shape == (50, 6) and observation.dtype == np.float32
    assert env.observation_space.contains(observation)
    assert set(info) >= {"label", "force", "progress", "stop"}


def test_reset_with_a_seed_is_deterministic():
    env = gym.make("capsim/Dressing-v0", motion="vertical")
    runs = []
    for _ in range(2):
        observation, _ = env.reset(seed=7)
        rewards = [env.step(np.array([0.0, -0.001, 0.0, 0.0], dtype=np.float32))[1] for _ in range(5)]
        runs.append((observation, rewards))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def test_moving_away_from_the_arm_terminates_with_a_snag():
    # Up and sideways, 1 cm of each per step: the sleeve's loop can no longer reach round the arm.
    env = gym.make("capsim/Dressing-v0")
    env.reset(seed=0)
    for _ in range(60):
        _, reward, terminated, truncated, info = env.step(np.array([0.01, 0.01, 0.0, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and info["stop"] == "snag"


def test_unknown_task_or_motion_is_refused():
    with pytest.raises(ValueError, match="lateral"):
        gym.make("capsim/Bathing-v0", motion="lateral", sensor=Sensor(cover="gown"))
