"""Goal-conditioned networks, agents (TensorDict actors with stock TorchRL losses), the epsilon
schedule and the high agent's goal proposer.

The names are imported on first use (PEP 562), so that the torch-free epsilon schedule can be
imported by config validation without loading torch."""
from __future__ import annotations

import importlib

_HOME = {
    "ALGORITHMS": "agents", "CONTINUOUS_ALGORITHMS": "agents", "DISCRETE_ALGORITHMS": "agents", "Agent": "agents",
    "make_agent": "agents", "EpsilonSchedule": "exploration", "GoalConditionedMLP": "networks",
    "ScaledTanh": "networks", "bounds_of": "networks", "GoalProposer": "proposer", "action_spec_for": "proposer",
    "make_high_agent": "proposer",
}

__all__ = list(_HOME)


def __getattr__(name):
    if name in _HOME:
        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
