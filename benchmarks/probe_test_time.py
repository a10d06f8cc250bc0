"""What limits a trained LRGP run on Simple MiniGrid at test time: a probe of final checkpoints.

For each run directory, on ``--episodes`` deterministic test episodes (the run's own evaluation
seed), it prints the success rate and the share of episodes that end on more than Hh proposals:

- ``run's rule``: the evaluation as ``evaluate.py`` does it (the run's ``lrgp.test_retry``);
- ``policy retry``: a penalised proposal's retry is a sample of the high policy (its training-time
  distribution) instead of the author's integer noise in {-1, 0, 1};
- ``noise 2``: the retry's integer noise is drawn from {-2, ..., 2};

and, under the run's rule, how many "not reachable" answers of the tabular reachability would be
"reachable" had the agent faced another direction (a direction-free table's gain).

Usage: ``python benchmarks/probe_test_time.py <run dir> [<run dir> ...] [--episodes 500]``
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import torch  # noqa: E402

from evaluate import load_learner  # noqa: E402
from lrgp_torchrl.training.metrics import episode_metrics  # noqa: E402


def evaluate(run_dir: str, episodes: int, variant: str) -> dict:
    learner, cfg, _ = load_learner(run_dir, episodes)
    if cfg.algorithm != "lrgp" or not cfg.env.name.startswith("minigrid"):
        raise SystemExit(f"{run_dir}: an LRGP run on Simple MiniGrid is needed, got {cfg.algorithm} on {cfg.env.name}")
    col = learner.eval_collector
    propose, last = learner.proposer.propose, {}

    def remember(td, explore=False):
        last["td"] = td
        return propose(td, explore=explore)

    learner.proposer.propose = remember
    if variant == "policy retry":
        col._noisy = lambda goal: propose(last["td"], explore=True)
    elif variant == "noise 2":
        col._noisy = lambda goal: col.goal_space.to_point(
            goal + torch.randint(-2, 3, goal.shape, generator=col.generator, device=goal.device).float())
    counts = {"not_reachable": 0, "other_direction": 0}
    if variant == "run's rule":
        query = learner.reachability.query

        def counting(states, goals, epsilon=0.0, generator=None):
            out = query(states, goals, epsilon, generator)
            need = col.s["alive"] & ~col.s["in_run"]  # the envs whose answer is used
            turned = torch.zeros_like(out)
            for d in range(4):
                turned |= query(torch.cat([states[:, :2], torch.full_like(states[:, 2:], d)], -1), goals)
            counts["not_reachable"] += int((need & ~out).sum())
            counts["other_direction"] += int((need & ~out & turned).sum())
            return out

        learner.reachability.query = counting
    m = episode_metrics(learner.evaluate())
    return {"success_rate": m["success_rate"], "max_proposals_rate": m["max_proposals_rate"], **counts}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--episodes", type=int, default=500)
    args = p.parse_args(argv)
    print("| run | variant | success | more than Hh proposals | not reachable answers | reachable facing another way |")
    print("|---|---|---|---|---|---|")
    for run in args.run_dirs:
        for variant in ("run's rule", "policy retry", "noise 2"):
            r = evaluate(run, args.episodes, variant)
            extra = ((f"{r['not_reachable']}", f"{r['other_direction']}") if variant == "run's rule" else ("", ""))
            print(f"| {os.path.basename(os.path.normpath(run))} | {variant} | {r['success_rate']:.3f} | "
                  f"{r['max_proposals_rate']:.3f} | {extra[0]} | {extra[1]} |")


if __name__ == "__main__":
    main()
