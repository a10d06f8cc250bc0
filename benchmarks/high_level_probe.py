"""What a trained LRGP high level proposes: a probe of a run's final checkpoint.

- The greedy (test-time) first proposal at the start states of ``--episodes`` test episodes: the
  share that would be penalised (equal to the episode goal, already achieved, or never visited),
  which a deterministic proposer repeats under the author's test rule.
- For a SAC high level, the mean log-probability of its sampled proposals on ``--samples``
  transitions of its replay buffer: ``-alpha`` times it is the entropy term that every
  bootstrapped (Bellman) target adds per proposal.

Usage: ``python benchmarks/high_level_probe.py <run dir> [--episodes 50] [--samples 2048]``
"""
from __future__ import annotations

import argparse
import os
import sys
import warnings

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=50, help="test start states (default 50)")
    p.add_argument("--samples", type=int, default=2048, help="high-level transitions for the log-probability")
    args = p.parse_args(argv)
    from evaluate import load_learner

    from lrgp_torchrl.training.checkpoint import load_buffer_state_dict, load_checkpoint

    learner, cfg, info = load_learner(args.run_dir, args.episodes)
    if cfg.algorithm != "lrgp":
        raise SystemExit(f"error: {args.run_dir} is a flat baseline ({cfg.algorithm}): no high level")
    torch.manual_seed(0)
    env = learner.eval_env
    td = env.reset()
    start = TensorDict(observation=td["observation"], desired_goal=td["desired_goal"], batch_size=td.batch_size)
    goal = learner.proposer.propose(start, explore=False)
    same = env.goal_achieved(goal, td["desired_goal"])
    achieved = env.goal_achieved(td["achieved_goal"], goal)
    allowed = (learner.visited.query(goal, epsilon=0.0) if learner.visited is not None
               else torch.ones_like(same))
    print(f"run {args.run_dir}: agent.high={cfg.agent.high.algorithm}, checkpoint at episode "
          f"{info['checkpoint_episode']}; greedy first proposal at {args.episodes} test start states:")
    print(f"  equal to the episode goal: {same.float().mean().item():.3f}; already achieved: "
          f"{achieved.float().mean().item():.3f}; never visited: {(~allowed).float().mean().item():.3f}; "
          f"penalised in all: {(same | achieved | ~allowed).float().mean().item():.3f}")
    if cfg.agent.high.algorithm == "sac":
        ckpt = load_checkpoint(os.path.join(args.run_dir, "checkpoints", "last.pt"))
        load_buffer_state_dict(learner.high_buffer, ckpt["learner"]["high_buffer"])
        with warnings.catch_warnings():  # a sample size other than the buffer's batch size is intended
            warnings.simplefilter("ignore")
            batch = learner.high_buffer.sample(args.samples)
        actor = learner.high.loss_module.actor_network
        with torch.no_grad():
            dist = actor.get_dist(batch.select("observation", "desired_goal"))
            log_prob = dist.log_prob(dist.sample())
        alpha = float(learner.high.loss_module.log_alpha.exp())
        print(f"  SAC: mean log-probability of sampled proposals {log_prob.mean().item():.2f} on {args.samples} "
              f"high-level transitions; entropy term per bootstrapped proposal -alpha log pi = "
              f"{-alpha * log_prob.mean().item():.2f} (alpha {alpha:g})")


if __name__ == "__main__":
    main()
