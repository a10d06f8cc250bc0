"""How far uniform random torques take the goal Pendulum from its start at the bottom.

The sparse goal Pendulum (thesis Section 5.1.2) gives no reward signal until the goal (up, within
0.15 rad and 1 rad/s) is reached once; this measures whether undirected exploration ever gets
there: B episodes of ``--steps`` steps with torques drawn uniformly from [-2, 2] each step.

Usage: ``python benchmarks/pendulum_random.py [--episodes 4096] [--steps 200] [--seed 0]``
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from lrgp_torchrl.envs import make_env  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=4096)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    gen = torch.Generator().manual_seed(args.seed)
    env = make_env("pendulum", batch_size=(args.episodes,), seed=args.seed, max_steps=args.steps)
    td = env.reset()
    reached = torch.zeros(args.episodes, dtype=torch.bool)
    highest = torch.full((args.episodes,), -1.0)  # max cos(theta) over the episode: 1 is up
    fastest = torch.zeros(args.episodes)
    for _ in range(args.steps):
        action = torch.rand(args.episodes, 1, generator=gen) * 4 - 2
        td = env.step(td.set("action", action))["next"]
        reached |= td["terminated"].squeeze(-1)
        highest = torch.maximum(highest, td["observation"][:, 0])
        fastest = torch.maximum(fastest, td["observation"][:, 2].abs())
    print(f"{args.episodes} episodes of {args.steps} uniform random torques from the bottom:")
    print(f"  reached the goal: {reached.float().mean().item():.4f}")
    print(f"  highest point, median cos(theta): {highest.median().item():.3f} (1 = up, -1 = down); "
          f"above horizontal at least once: {(highest > 0).float().mean().item():.4f}")
    print(f"  largest |theta_dot|, median: {fastest.median().item():.2f} rad/s "
          f"(swinging up from rest at the bottom needs about 7.7 rad/s there)")


if __name__ == "__main__":
    main()
