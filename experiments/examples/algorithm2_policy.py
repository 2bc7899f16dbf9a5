"""Algorithm 2 as a policy in capsim/Dressing-v0 (or --env capsim/Bathing-v0): the estimator maps the
observation (the 50 x 6 reading window) to y_hat and the paper's PD law gives the action.

    python experiments/examples/algorithm2_policy.py [--env capsim/Dressing-v0] [--motion static]
        [--estimator model|likelihood|ground-truth|...] [--model assets/estimator_gown.pt] [--seed 0]

Any of `capsim.learning.estimators.ESTIMATORS`: with likelihood the policy inverts the fast path
(no model needed); with ground-truth it reads the true label from `info` instead. The policy hands the env its y_hat with each action (`ContourEnv.step(action, estimate)`),
so the step is Algorithm 2's and the episode is `python -m capsim.evaluate`'s trial 0 of
participant1 at the same --seed (`capsim.loop.envs`: seeds). (The env's sensor-fault monitor is
not calibrated on the model's training range, so with the model the two part where that check
would trip.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym

import capsim.loop.envs  # noqa: F401  (registers the environments)
from capsim import resources
from capsim.learning.estimators import ESTIMATORS, make_estimator
from capsim.loop.policy import ContourPolicy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="capsim/Dressing-v0")
    parser.add_argument("--motion", default="static", help="dressing: static, vertical or lateral")
    parser.add_argument("--estimator", default="model", choices=ESTIMATORS)
    parser.add_argument("--model", type=Path, default=None, help="checkpoint (default the shipped one)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    # The env itself: gymnasium's wrappers pass step() the action alone.
    env = gym.make(args.env, **({"motion": args.motion} if "Dressing" in args.env else {})).unwrapped
    scenario = env.scenario
    cover = scenario.task.cover
    estimator = make_estimator(args.estimator, model=args.model or resources.model_file(cover), cover=cover,
                               desired=scenario.task.desired)
    policy = ContourPolicy(estimator, scenario.gains, scenario.task.desired)
    observation, info = env.reset(seed=args.seed)
    steps, total, done = 0, 0.0, False
    while not done:
        action, estimate = policy(observation, info["label"])
        observation, reward, terminated, truncated, info = env.step(action, estimate=estimate)
        steps, total, done = steps + 1, total + reward, terminated or truncated
    print(f"{args.env} ({scenario.name}, {estimator.name}): {steps} steps ({steps / 10:.1f} s), return {total:.3f}, "
          f"stopped by {info['stop']}, success {info['success']}, progress {100 * info['progress']:.1f} cm")


if __name__ == "__main__":
    main()
