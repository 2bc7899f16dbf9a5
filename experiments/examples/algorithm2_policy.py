"""Algorithm 2 as a policy in capsim/Dressing-v0 (or --env capsim/Bathing-v0): the estimator maps the
observation (the 50 x 6 reading window) to y_hat and the paper's PD law gives the action.

    python experiments/examples/algorithm2_policy.py [--env capsim/Dressing-v0] [--motion static]
        [--estimator model|ground-truth] [--model assets/estimator_gown.pt] [--seed 0]

With --estimator ground-truth the policy reads the true label from `info` instead (no model
needed). The environment applies actions at y_hat = 0 (a step of the sensor frame), as the
Follower does for small y_hat; the PD law and its gains are those of capsim.evaluate.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

from capsim.learning.network import load_estimator
from capsim.loop.envs import run_episode  # importing registers the environments
from capsim.loop.policy import ContourPolicy, GroundTruth, Model
from capsim.loop.trial import SCENARIOS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="capsim/Dressing-v0")
    parser.add_argument("--motion", default="static", help="dressing: static, vertical or lateral")
    parser.add_argument("--estimator", default="model", choices=("model", "ground-truth"))
    parser.add_argument("--model", type=Path, default=None, help="checkpoint (default the shipped one)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = gym.make(args.env, **({"motion": args.motion} if "Dressing" in args.env else {}))
    scenario = env.unwrapped.scenario
    if args.estimator == "model":
        default = Path(__file__).resolve().parents[2] / "assets" / f"estimator_{scenario.cover}.pt"
        estimator = Model(load_estimator(args.model or default, expect_sensor={"cover": scenario.cover}))
    else:
        estimator = GroundTruth()
    policy = ContourPolicy(estimator, SCENARIOS[scenario.name].gains, scenario.desired)

    def act(observation: np.ndarray, info: dict) -> np.ndarray:
        action, _ = policy(observation, info["label"])
        return np.clip(action, env.action_space.low, env.action_space.high).astype(np.float32)

    steps, total, info = run_episode(env, act, args.seed)
    print(f"{args.env} ({scenario.name}, {estimator.name}): {steps} steps ({steps / 10:.1f} s), return {total:.3f}, "
          f"stopped by {info['stop']}, progress {100 * info['progress']:.1f} cm")


if __name__ == "__main__":
    main()
