"""Env steps per second of the goal envs (one thread), at B = 1 and B = 256 parallel envs.

Each env is stepped with ``env.step_and_maybe_reset`` (a step plus the partial reset of the envs
that are done), with random actions generated beforehand, after a short warm-up. Prints a
markdown table.

    python benchmarks/env_speed.py [--steps 2000] [--envs minigrid_empty pendulum] [--batch 1 256]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch

from lrgp_torchrl.envs import make_env
from lrgp_torchrl.utils import describe_machine

ENVS = ["minigrid_empty", "minigrid_fourrooms", "pendulum"]


def random_actions(env, steps: int, generator: torch.Generator) -> torch.Tensor:
    if env.action_spec.dtype.is_floating_point:
        low, high = env.action_spec.space.low, env.action_spec.space.high
        return low + (high - low) * torch.rand(steps, *env.action_spec.shape, generator=generator)
    return torch.randint(env.action_spec.space.n, (steps, *env.action_spec.shape), generator=generator)


def steps_per_second(name: str, batch: int, steps: int, warmup: int = 20) -> float:
    env = make_env(name, batch_size=(batch,), seed=0)
    actions = random_actions(env, steps + warmup, torch.Generator().manual_seed(0))
    td = env.reset()
    for t in range(warmup):
        td["action"] = actions[t]
        _, td = env.step_and_maybe_reset(td)
    start = time.perf_counter()
    for t in range(warmup, warmup + steps):
        td["action"] = actions[t]
        _, td = env.step_and_maybe_reset(td)
    return steps * batch / (time.perf_counter() - start)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="batched steps per measurement")
    parser.add_argument("--envs", nargs="+", default=ENVS)
    parser.add_argument("--batch", nargs="+", type=int, default=[1, 256])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"steps per measurement: {args.steps}; {describe_machine()}, 1 thread\n")
    print("| env | " + " | ".join(f"B={b} (env steps/s)" for b in args.batch) + " |")
    print("|---|" + "---:|" * len(args.batch))
    for name in args.envs:
        row = [f"{steps_per_second(name, b, args.steps):,.0f}" for b in args.batch]
        print(f"| {name} | " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
