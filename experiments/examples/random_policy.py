"""A random policy in capsim/Dressing-v0 (or --env capsim/Bathing-v0): one episode, its return and why it ended.

    python experiments/examples/random_policy.py [--env capsim/Dressing-v0] [--seed 0] [--scale 0.2]

Actions are drawn uniformly from `scale` times the action space. The bathing environment needs
the wet-cloth sensor fast path (capsim/data/fastpath_cloth.npz).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from capsim.loop.envs import run_episode  # importing registers the environments


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="capsim/Dressing-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scale", type=float, default=0.2, help="fraction of the action bounds")
    args = parser.parse_args()
    env = gym.make(args.env)
    rng = np.random.default_rng(args.seed)

    def act(observation: np.ndarray, info: dict) -> np.ndarray:
        return (args.scale * rng.uniform(env.action_space.low, env.action_space.high)).astype(np.float32)

    steps, total, info = run_episode(env, act, args.seed)
    print(f"{args.env}: {steps} steps ({steps / 10:.1f} s), return {total:.3f}, stopped by {info['stop']}, "
          f"progress {100 * info['progress']:.1f} cm")


if __name__ == "__main__":
    main()
