"""The gymnasium environments: registration, the env checker with and without the RL options, the
flat observation, the normalised action, bad actions, determinism, termination, a quiet force stop."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import capsim.loop.envs  # noqa: F401  (registers the environments)
from capsim.loop.envs import ACTION_LIMIT
from capsim.sensing.sensor import Sensor


@pytest.mark.parametrize("options", [{}, {"flat_observation": True, "normalized_actions": True}])
@pytest.mark.parametrize("env_id", ["capsim/Dressing-v0", "capsim/Bathing-v0"])
def test_env_checker_passes(env_id, options):
    # The gown model stands in for the bathing sensor, to keep the test short.
    env = gym.make(env_id, sensor=Sensor(cover="gown"), **options)
    check_env(env.unwrapped)
    observation, info = env.reset(seed=3)
    assert observation.shape == ((300,) if options else (50, 6)) and observation.dtype == np.float32
    assert env.observation_space.contains(observation)
    assert env.action_space.high.tolist() == pytest.approx([1.0] * 4 if options else ACTION_LIMIT.tolist())
    assert set(info) >= {"label", "force", "progress", "stop", "success"}


def test_the_flat_observation_is_the_window_row_by_row_and_a_normalised_action_is_scaled_by_the_limit():
    plain = gym.make("capsim/Dressing-v0", motion="vertical")
    rl = gym.make("capsim/Dressing-v0", motion="vertical", flat_observation=True, normalized_actions=True)
    window, _ = plain.reset(seed=5)
    flat, _ = rl.reset(seed=5)
    np.testing.assert_array_equal(flat, window.reshape(300))
    assert flat[6 * 49 + 2] == window[49, 2]  # the newest sample of electrode 2
    for a in ([0.5, -0.25, 0.1, -1.0], [3.0, 0.0, 0.0, 0.0]):  # the second clipped to 1
        a = np.array(a, dtype=np.float32)
        window, reward, *_ = plain.step(np.clip(a.astype(float), -1, 1) * ACTION_LIMIT)  # u = ACTION_LIMIT a, in float64
        flat, scaled_reward, *_ = rl.step(a)
        np.testing.assert_array_equal(flat, window.reshape(300))
        assert scaled_reward == reward


@pytest.mark.parametrize("action", [0.01, [0.01], [0.0, 0.01, 0.0], np.zeros((1, 4)), [0.0, np.nan, 0.0, 0.0],
                                    [np.inf, 0.0, 0.0, 0.0]])
def test_an_action_of_another_shape_or_not_finite_is_refused(action):
    env = gym.make("capsim/Dressing-v0", normalized_actions=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4,\)|finite"):
        env.step(action)


def test_a_force_stop_prints_nothing():
    # The force stop is a logging warning of the "capsim" logger, which has a NullHandler: with
    # logging not configured (no handler at the root, as in a plain script), nothing reaches the
    # terminal. A jerk of the limb into the sensor stops the episode within 2 s.
    script = (
        "import gymnasium as gym, numpy as np, capsim\n"
        "env = gym.make('capsim/Dressing-v0', faults=['jerk:at=0.5'], time_limit=3.0)\n"
        "env.reset(seed=0)\n"
        "while True:\n"
        "    *_, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))\n"
        "    if terminated or truncated:\n"
        "        break\n"
        "assert info['stop'] == 'force', info['stop']\n"
    )
    run = subprocess.run([sys.executable, "-c", script], check=False, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert (run.stdout, run.stderr) == ("", "")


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
        _, _, terminated, truncated, info = env.step(np.array([0.01, 0.01, 0.0, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and info["stop"] == "snag"


def test_unknown_task_or_motion_is_refused():
    with pytest.raises(ValueError, match="lateral"):
        gym.make("capsim/Bathing-v0", motion="lateral", sensor=Sensor(cover="gown"))
