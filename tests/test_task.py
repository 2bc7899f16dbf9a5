"""The tasks' episodes: an env episode under the paper's policy is `run_trial`'s trial of the same
seed, the env's seeds map to the trials', and episodes stepped side by side are those run alone."""

import numpy as np
import pytest

from capsim.constants import WINDOW
from capsim.learning.estimators import GroundTruth
from capsim.loop.envs import ContourEnv
from capsim.loop.policy import ContourPolicy
from capsim.loop.task import BATHING, DRESSING
from capsim.loop.trial import SCENARIOS, run_trial, trial_seed
from capsim.sensing.sensor import Sensor

SEED = 3


def _env_episode(env: ContourEnv, policy: ContourPolicy, seed: int) -> dict:
    """Run one env episode with Algorithm 2's policy, passing it the estimate as the trial does."""
    observation, info = env.reset(seed=seed)
    done = False
    while not done:
        action, estimate = policy(observation, info["label"])
        observation, _, terminated, truncated, info = env.step(action, estimate=estimate)
        done = terminated or truncated
    return info


@pytest.mark.parametrize("name, motion, time_limit, faults, stop", [
    ("dressing-static", "static", None, (), "end"),  # the whole traverse, the sleeve on the upper arm
    ("dressing-lateral", "lateral", 4.0, (), "time"),  # the motion, seeded as the trial's
    ("dressing-static", "static", None, ("dropout:at=2",), "fault"),  # the back-off from a detected fault
    ("bathing-leg", "static", 3.0, (), "time"),  # the washcloth laid on the skin, the press unbounded
])
def test_an_env_episode_under_the_papers_policy_is_the_trial_of_the_same_seed(name, motion, time_limit, faults, stop):
    scenario = SCENARIOS[name]
    sensor = Sensor(cover=scenario.task.cover)
    result = run_trial(scenario, "participant1", 0, GroundTruth(), sensor=sensor, seed=SEED, time_limit=time_limit,
                       faults=faults)
    env = ContourEnv(scenario.task.name, motion=motion, sensor=sensor, time_limit=time_limit, faults=faults)
    assert env.scenario is scenario
    info = _env_episode(env, ContourPolicy(GroundTruth(), scenario.gains, scenario.task.desired), SEED)
    metrics = result["metrics"]
    assert metrics["stop"] == stop and metrics["success"] == (stop == "end")
    assert (info["stop"], info["success"]) == (metrics["stop"], metrics["success"])
    forces = np.linalg.norm(np.array(env.episode.follower.forces)[WINDOW:], axis=1)
    np.testing.assert_array_equal(forces, result["series"]["force_n"])
    own = env.episode.metrics()  # the sleeve's or the powder's
    assert own == {key: metrics[key] for key in own}


def test_a_reset_with_a_seed_is_trial_0_and_each_reset_after_it_the_next_trial():
    gown = Sensor(cover="gown")
    env = ContourEnv("dressing", motion="vertical", sensor=gown)
    env.reset(seed=SEED)
    observation, _ = env.reset()
    assert (env.run_seed, env.trial) == (SEED, 1)
    second = DRESSING.episode("participant1", "dressing", "vertical", sensor=gown,
                              seed=trial_seed(SEED, "dressing-vertical", "participant1", 1))
    second.start()
    np.testing.assert_array_equal(observation, second.observation.astype(np.float32))
    again, _ = env.reset(seed=SEED)
    assert env.trial == 0 and not np.array_equal(again, observation)


def test_episodes_stepped_side_by_side_are_the_episodes_run_alone():
    gown, cloth = Sensor(cover="gown"), Sensor(cover="wet_cloth")
    action = np.array([0.0, -0.002, 0.0, 0.01])

    def episodes():
        return [DRESSING.episode("participant1", "dressing", "vertical", sensor=gown, seed=1, time_limit=1.0),
                BATHING.episode("participant2", "bathing_leg", "static", sensor=cloth, seed=2, time_limit=1.0),
                DRESSING.episode("participant1", "dressing", "vertical", sensor=gown, seed=2, time_limit=1.0)]

    alone = episodes()
    for episode in alone:
        episode.start()
        while episode.stop is None:
            episode.step(action)
    together = episodes()
    for episode in together:
        episode.start()
    while any(episode.stop is None for episode in together):
        for episode in together:
            if episode.stop is None:
                episode.step(action)
    for one, other in zip(alone, together):
        assert one.stop == other.stop == "time"
        np.testing.assert_array_equal(one.follower.forces, other.follower.forces)
        np.testing.assert_array_equal(one.follower.counts, other.follower.counts)
        assert one.metrics() == other.metrics()
    assert not np.array_equal(alone[0].follower.counts, alone[2].follower.counts)  # the seeds differ
