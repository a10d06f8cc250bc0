"""Using lrgp_torchrl's pieces inside a plain TorchRL pipeline.

1. A flat DDQN + HER agent on a stock ``torchrl.collectors.Collector`` and ``ReplayBuffer``, with
   HER as a write-side replay-buffer transform (``HERTransform``).
2. The LRGP hierarchical collector on its own: B parallel episodes with goal stacks, writing the
   low level's HER transitions and the high level's expanded transitions into TorchRL buffers.

    python examples/compose_with_torchrl.py [--episodes 300]
"""
from __future__ import annotations

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer

from lrgp_torchrl.collectors import HierarchicalCollector
from lrgp_torchrl.data import HERTransform, HindsightExperienceReplay, TabularReachability
from lrgp_torchrl.envs import make_env
from lrgp_torchrl.modules import make_agent, make_high_agent
from lrgp_torchrl.training.loop import evaluate_flat


def flat_ddqn_her(episodes: int, seed: int = 0) -> float:
    env = make_env("minigrid_empty", batch_size=(8,), size=5, seed=seed)
    obs, goal = env.observation_spec["observation"][0], env.observation_spec["desired_goal"][0]
    agent = make_agent("ddqn", obs, goal, env.action_spec[0], gamma=0.98, name="flat")
    agent.set_epsilon(0.3)
    # HER on the write side: a stock Collector batch [B, T] goes in, complete episodes' originals +
    # relabelled transitions come out (goals from the same episode's future next achieved goals)
    rb = ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=128,
                      transform=HERTransform(env.goal_achieved, env.batch_size, env.max_episode_steps))
    collector = Collector(env, lambda td: agent.act(td, explore=True), frames_per_batch=8 * 8, total_frames=-1)
    done = 0
    for batch in collector:
        rb.extend(batch)
        n = int(batch["next", "done"].sum())
        done += n
        for _ in range(5 * n):
            if len(rb) >= 128:
                agent.update(rb.sample())
        if done >= episodes:
            break
    collector.shutdown()
    test = make_env("minigrid_empty", batch_size=(50,), size=5, seed=seed + 1)
    return float(evaluate_flat(test, agent)["success"].float().mean())


def lrgp_collector(episodes: int, seed: int = 0) -> dict:
    env = make_env("minigrid_empty", batch_size=(8,), size=5, seed=seed)
    obs, goal = env.observation_spec["observation"][0], env.observation_spec["desired_goal"][0]
    low = make_agent("ddqn", obs, goal, env.action_spec[0], name="low")
    high, proposer = make_high_agent("sac", obs, env.goal_space)
    low_rb = ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=128)
    high_rb = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=128)
    collector = HierarchicalCollector(
        env, proposer, low, TabularReachability(env.state_space, env.goal_space), None,
        low_horizon=4, high_horizon=15, run_limit="forward", low_buffer=low_rb, high_buffer=high_rb,
        her=HindsightExperienceReplay(env.goal_achieved, 8, env.max_episode_steps), total_episodes=episodes,
        seed=seed)
    collector.epsilon = 0.3
    low.set_epsilon(0.3)
    successes = []
    for stats in collector:  # per-episode statistics of the episodes that finished
        successes += stats["success"].tolist()
        for _ in range(5 * stats.shape[0]):
            low.update(low_rb.sample()) if len(low_rb) >= 128 else None
            high.update(high_rb.sample()) if len(high_rb) >= 128 else None
    last = successes[-100:]
    return {"episodes": len(successes), "train_success_last_100": sum(last) / max(len(last), 1),
            "low_buffer": len(low_rb), "high_buffer": len(high_rb)}


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=300)
    args = p.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(1)
    print(f"flat DDQN+HER on a stock Collector, test success: {flat_ddqn_her(args.episodes):.3f}")
    print("LRGP hierarchical collector:", lrgp_collector(args.episodes))
