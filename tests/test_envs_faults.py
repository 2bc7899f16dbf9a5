"""Faults in the gymnasium environments: a make kwarg, replaced per episode by reset options."""

import gymnasium as gym
import numpy as np
import pytest

import capsim.loop.envs  # noqa: F401  (registers the environments)
from capsim.loop.faults import FaultError


def _episode(env, **reset):
    env.reset(seed=0, **reset)
    for steps in range(1, 40):
        _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        if terminated or truncated:
            return steps, info
    return steps, info


def test_a_dropout_given_to_make_is_detected_and_ends_the_episode():
    env = gym.make("capsim/Dressing-v0", faults=["dropout:at=0.5"])
    steps, info = _episode(env)
    assert info["stop"] == "fault" and info["fault_detected"]
    assert any("fault injected: dropout" in e for e in info["events"])
    assert steps < 30
    # reset options replace the faults for one episode: none here
    env.reset(seed=0, options={"faults": []})
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.zeros(4, dtype=np.float32))
        assert not terminated and not info["fault_detected"]


def test_bad_faults_are_refused():
    with pytest.raises(FaultError):
        gym.make("capsim/Dressing-v0", faults=["glitch"])
    env = gym.make("capsim/Dressing-v0")
    with pytest.raises(FaultError):
        env.reset(options={"faults": ["stuck:electrode=7"]})
