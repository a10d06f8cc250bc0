"""Data pieces of LRGP: HER for the low level (thesis Section 2.3.2), the high-level transition
expansion and penalties (Section 4.3.2), reachability (Section 4.3.3) and the visited-goal history
(Section 4.3.4)."""
from .her import HER_STRATEGIES, HERTransform, HindsightExperienceReplay, her_relabel
from .high_level import (
    ESTIMATORS,
    HighLevelTransitionsTransform,
    batched_high_level_transitions,
    count_high_level_transitions,
    high_level_transitions,
    penalty_transitions,
)
from .lookup_tables import CellTable, ToleranceTable
from .reachability import MLPReachability, Reachability, TabularReachability, run_reachable_pairs
from .storage import GatherTensorStorage, has_own_generator, sample_batches
from .visited_goals import VisitedGoals

__all__ = [
    "HER_STRATEGIES", "HERTransform", "HindsightExperienceReplay", "her_relabel",
    "ESTIMATORS", "HighLevelTransitionsTransform", "batched_high_level_transitions", "count_high_level_transitions",
    "high_level_transitions",
    "penalty_transitions", "CellTable", "ToleranceTable", "MLPReachability", "Reachability", "TabularReachability",
    "run_reachable_pairs", "VisitedGoals", "GatherTensorStorage", "has_own_generator", "sample_batches",
]
