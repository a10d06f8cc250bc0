"""Evaluation metrics (thesis Figure 5.8; docs/design.md's ``eval.csv`` columns).

One home for turning test-episode statistics into the numbers every run writes, LRGP and flat
baselines alike (columns that do not apply to a flat baseline stay empty).
"""
from __future__ import annotations

import math

from tensordict import TensorDictBase

__all__ = ["EVAL_COLUMNS", "episode_metrics", "success_auc"]

EVAL_COLUMNS = (
    "episode", "env_steps", "success_rate", "subgoals_mean", "subgoals_success_mean", "steps_success_mean",
    "max_proposals_rate", "low_success_rate", "high_buffer", "low_buffer", "reachable_size", "allowed_size",
    "wall_time_s",
)


def _mean(x) -> float:
    # summed in float64 and divided in Python: 45 successes of 50 is 0.9, not float32's 0.8999999761
    return float(x.double().sum()) / x.numel() if x.numel() else math.nan


def episode_metrics(stats: TensorDictBase) -> dict:
    """Metrics of a batch of test episodes: ``success`` and ``steps`` always; ``proposals``,
    ``runs``, ``run_successes``, ``max_proposals`` for hierarchical episodes."""
    success = stats["success"].bool()
    out = {
        "success_rate": _mean(success),
        "steps_success_mean": _mean(stats["steps"][success]),
    }
    if "proposals" in stats.keys():
        out["subgoals_mean"] = _mean(stats["proposals"])
        out["subgoals_success_mean"] = _mean(stats["proposals"][success])
        out["max_proposals_rate"] = _mean(stats["max_proposals"])
        runs = int(stats["runs"].sum())
        out["low_success_rate"] = float(stats["run_successes"].sum()) / runs if runs else math.nan
    return out


def success_auc(curve) -> float:
    """The area under the test-success curve: the mean test success over a run's evaluations
    (``curve``: ``(episode, success_rate)`` pairs), what ``train.py`` returns to sweepers; NaN
    without evaluations."""
    return sum(s for _, s in curve) / len(curve) if curve else float("nan")
