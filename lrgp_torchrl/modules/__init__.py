"""Goal-conditioned networks, agents (TensorDict actors with stock TorchRL losses), the epsilon
schedule and the high agent's goal proposer."""
from .agents import ALGORITHMS, CONTINUOUS_ALGORITHMS, DISCRETE_ALGORITHMS, Agent, make_agent
from .exploration import EpsilonSchedule
from .networks import GoalConditionedMLP, ScaledTanh, bounds_of
from .proposer import GoalProposer, action_spec_for, make_high_agent

__all__ = [
    "ALGORITHMS", "CONTINUOUS_ALGORITHMS", "DISCRETE_ALGORITHMS", "Agent", "make_agent",
    "EpsilonSchedule", "GoalConditionedMLP", "ScaledTanh", "bounds_of",
    "GoalProposer", "action_spec_for", "make_high_agent",
]
