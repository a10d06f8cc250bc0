"""The hierarchical collector of LRGP (thesis Algorithm 4.1) and its goal stack."""
from .goal_stack import GoalStack
from .hierarchical import EPISODE_STATS, HierarchicalCollector

__all__ = ["GoalStack", "HierarchicalCollector", "EPISODE_STATS"]
