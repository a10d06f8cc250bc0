"""The history of visited goals (thesis Section 4.3.4, "Incomplete goal spaces").

Some points of a goal space can never be reached (walls in FourRooms, forbidden angles): a
proposal there would never be achieved, and hindsight transitions would not penalise it. Every
state visited in training is mapped to the goal space and added to a history; just after a
proposal, a look-up says whether it was ever visited. If not, the proposal is not pushed and gets
the maximum penalty (:func:`lrgp_torchrl.data.high_level.penalty_transitions`). The look-up is
epsilon-greedy (True with probability epsilon regardless of the history), for exploration.

The history is tabular, like the is reachable table (Section 4.3.3): a dense bool table over the
cells of a discrete goal space (the thesis's FourRooms 15x15 history ends with its 200 free
cells), a tolerance look-up (eq. 5.2, :class:`~lrgp_torchrl.data.reachability.ToleranceTable`)
for a continuous one.
"""
from __future__ import annotations

import torch

from lrgp_torchrl.data.lookup_tables import CellTable, ToleranceTable, check_points, epsilon_greedy, in_space, on_device
from lrgp_torchrl.envs.goal_space import Space

__all__ = ["VisitedGoals"]


class VisitedGoals:
    """History of visited goals of ``goal_space``.

    Args:
        goal_space: the goal space (discrete cells or a continuous box with tolerances).
        capacity: FIFO size (distinct cells for a discrete space, points for a continuous one);
            None: unbounded.
        device: where the table lives.
        backend: discrete spaces only, as in :class:`~lrgp_torchrl.data.reachability.CellTable`.
    """

    def __init__(self, goal_space: Space, capacity: int | None = None, device="cpu", backend: str = "auto"):
        self.goal_space = goal_space
        self.device = torch.device(device)
        if goal_space.discrete:
            self._table = CellTable(goal_space.n_cells, capacity, backend, device)
        else:
            self._table = ToleranceTable(goal_space, capacity, device)

    def __len__(self) -> int:
        """Number of entries: distinct cells (discrete), stored goals (continuous)."""
        return len(self._table)

    def add(self, goals: torch.Tensor, check: bool = True, mask: torch.Tensor | None = None):
        """Add visited goals ``[P, dg]`` (the achieved goals of visited states); with ``mask``
        (``[P]`` bool) only the rows where it is True (the collector's acting envs: no boolean
        indexing on a discrete space). ``check=False`` skips the validation (and its host sync)
        for goals an env of this goal space produced."""
        if check:
            goals = check_points(goals, self.goal_space.dim, "goals")
            if mask is not None:  # validated: only the rows that are added are checked
                if tuple(mask.shape) != tuple(goals.shape[:1]):
                    raise ValueError(f"mask must have shape [{goals.shape[0]}], got {tuple(mask.shape)}")
                goals, mask = goals[mask.to(goals.device, torch.bool)], None
        goals = on_device(goals, self.device)
        if mask is not None:
            mask = on_device(mask if mask.dtype == torch.bool else mask.bool(), self.device)
        if self.goal_space.discrete:
            if check and not bool(in_space(self.goal_space, goals).all()):
                raise ValueError("goals must be integer points of the discrete goal space")
            if mask is None:
                self._table.add(self.goal_space.index(goals))
            else:
                self._table.add_valid(self.goal_space.index(goals), mask)
        else:
            self._table.add(goals if mask is None else goals[mask])

    def query(self, goals: torch.Tensor, epsilon: float = 0.0,
              generator: torch.Generator | None = None) -> torch.Tensor:
        """``[Q]`` bool: was each goal visited (True with probability ``epsilon`` regardless)."""
        out_device = goals.device
        goals = on_device(check_points(goals, self.goal_space.dim, "goals"), self.device)
        if self.goal_space.discrete:
            valid = in_space(self.goal_space, goals)
            found = self._table.contains_valid(torch.where(valid, self.goal_space.index(goals), 0)) & valid
        else:
            found = self._table.contains(goals)
        return on_device(epsilon_greedy(found, epsilon, generator), out_device)

    def state_dict(self) -> dict:
        return {"table": self._table.state_dict()}

    def load_state_dict(self, state: dict):
        self._table.load_state_dict(state["table"])
