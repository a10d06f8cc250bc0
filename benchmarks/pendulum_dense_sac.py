"""Sanity check of the goal Pendulum and the SAC agent: with a dense reward, SAC learns the swing-up.

The goal Pendulum's sparse task (thesis Section 5.1.2) is learned by no method here
(docs/results.md). This script separates the two possible causes: it trains the same
``make_agent("sac")`` agent (4 x 128 networks, AdamW 3e-4, batch 256) on the same
``GoalPendulumEnv`` dynamics and starts (bottom, at rest), with gymnasium Pendulum-v1's dense cost
as reward, ``-(theta^2 + 0.1 theta_dot^2 + 0.001 u^2)``, gamma 0.99 and a learned alpha (the
usual Pendulum-v1 SAC settings), and the env's own termination on reaching the goal (up within
0.15 rad and 1 rad/s). It then reports the share of greedy 200-step test episodes that reach the
goal, the sparse task's success criterion. If that share is high, the dynamics allow the swing-up
within 200 steps and the agent can learn it: what the sparse task lacks is a reward signal that
random exploration never finds.

    python benchmarks/pendulum_dense_sac.py [--steps 30000] [--envs 4] [--seed 0]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import torch  # noqa: E402
from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer  # noqa: E402

from lrgp_torchrl.envs import GoalPendulumEnv  # noqa: E402
from lrgp_torchrl.modules import make_agent  # noqa: E402


def dense_reward(achieved_goal: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Pendulum-v1's reward of the state a step starts from: ``-(th^2 + 0.1 thdot^2 + 0.001 u^2)``."""
    theta, theta_dot = achieved_goal.unbind(-1)
    return -(theta.pow(2) + 0.1 * theta_dot.pow(2) + 0.001 * action.squeeze(-1).pow(2)).unsqueeze(-1)


@torch.no_grad()
def greedy_success(agent, episodes: int, seed: int) -> float:
    env = GoalPendulumEnv(batch_size=(episodes,), seed=seed)
    td, reached = env.reset(), torch.zeros(episodes, dtype=torch.bool)
    for _ in range(env.max_episode_steps):
        nxt = env.step(agent.act(td.select("observation", "desired_goal"), explore=False))["next"]
        reached |= nxt["terminated"].squeeze(-1)
        td = nxt.select("observation", "achieved_goal", "desired_goal")
        if bool((nxt["done"].squeeze(-1) | reached).all()):
            break
    return float(reached.float().mean())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=30_000, help="env steps in all (default 30,000)")
    p.add_argument("--envs", type=int, default=4, help="parallel training envs (default 4)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--test-episodes", type=int, default=100)
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    env = GoalPendulumEnv(batch_size=(args.envs,), seed=args.seed)
    spec = env.observation_spec
    agent = make_agent("sac", spec["observation"][0], spec["desired_goal"][0], env.action_spec[0],
                       name="dense", gamma=0.99, fixed_alpha=False)
    rb = ReplayBuffer(storage=LazyTensorStorage(args.steps), sampler=RandomSampler(), batch_size=256)
    td, t0, steps, returns, ep_return = env.reset(), time.perf_counter(), 0, [], torch.zeros(args.envs)
    print(f"{'env steps':>9} {'episodes':>8} {'mean return (last 20)':>22} {'greedy success':>14} {'time':>6}")
    while steps < args.steps:
        with torch.no_grad():
            step = agent.act(td.select("observation", "achieved_goal", "desired_goal"), explore=steps >= 2_000)
        if steps < 2_000:  # random warm-up actions
            step["action"] = env.action_spec.rand()
        out, td = env.step_and_maybe_reset(step)
        out.set(("next", "reward"), dense_reward(out["achieved_goal"], out["action"]))
        rb.extend(out.select("observation", "desired_goal", "action",
                             ("next", "observation"), ("next", "desired_goal"), ("next", "reward"),
                             ("next", "done"), ("next", "terminated")))
        ep_return += out["next", "reward"].squeeze(-1)
        done = out["next", "done"].squeeze(-1)
        returns += ep_return[done].tolist()
        ep_return[done] = 0.0
        steps += args.envs
        if len(rb) >= 1_000:
            for _ in range(args.envs):
                agent.update(rb.sample())
        if steps % 5_000 < args.envs:
            last = returns[-20:]
            print(f"{steps:9d} {len(returns):8d} {sum(last) / max(len(last), 1):22.1f} "
                  f"{greedy_success(agent, args.test_episodes, args.seed + 1):14.2f} "
                  f"{time.perf_counter() - t0:5.0f}s", flush=True)
    print(f"final greedy success (reaches the goal within 200 steps, {args.test_episodes} test episodes): "
          f"{greedy_success(agent, args.test_episodes, args.seed + 1):.2f}")


if __name__ == "__main__":
    main()
