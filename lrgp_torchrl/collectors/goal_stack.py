"""The goal stack of LRGP (thesis Section 4.2, Algorithm 4.1), batched over B episodes.

Each episode's stack holds the episode goal at the bottom and the subgoals proposed on top of
it; the low agent pursues the top goal, in strict last-in first-out order. After a run every goal
that the run's end state achieves is popped from the top; an empty stack means the episode goal
was achieved. Tensors: ``goals`` ``[B, capacity, goal_dim]`` and ``depth`` ``[B]``.
"""
from __future__ import annotations

from typing import Callable

import torch

__all__ = ["GoalStack"]


class GoalStack:
    """B goal stacks of at most ``capacity`` goals each (``Hh + 1``: the episode goal and at most
    Hh proposals)."""

    def __init__(self, batch: int, capacity: int, goal_dim: int, device="cpu"):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.goals = torch.zeros(batch, capacity, goal_dim, device=device)
        self.depth = torch.zeros(batch, dtype=torch.long, device=device)
        self._rows = torch.arange(batch, device=device)
        self._slots = torch.arange(capacity, device=device)
        # the top goal of each stack, kept up to date by reset, push and pop (read every tick, at
        # B = 1 more often than the stack changes; replaced, never written in place)
        self._top = torch.zeros(batch, goal_dim, device=device)

    def _read_top(self) -> None:
        self._top = self.goals[self._rows, (self.depth - 1).clamp(min=0)]

    def reset(self, goals: torch.Tensor, mask: torch.Tensor) -> None:
        """Start the stacks of the envs in ``mask`` anew with their episode goal."""
        self.goals[:, 0] = torch.where(mask.unsqueeze(-1), goals, self.goals[:, 0])
        self.depth = torch.where(mask, torch.ones_like(self.depth), self.depth)
        self._top = torch.where(mask.unsqueeze(-1), goals, self._top)

    def top(self) -> torch.Tensor:
        """The goal on top of each stack (``[B, goal_dim]``; the bottom slot for an empty stack)."""
        return self._top

    def push(self, goals: torch.Tensor, mask: torch.Tensor) -> None:
        """Push ``goals[b]`` onto stack b where ``mask[b]``."""
        if bool((mask & (self.depth >= self.capacity)).any()):
            raise RuntimeError(f"goal stack overflow: capacity {self.capacity} (Hh + 1) exceeded")
        slot = self.depth.clamp(max=self.capacity - 1)
        current = self.goals[self._rows, slot]
        self.goals[self._rows, slot] = torch.where(mask.unsqueeze(-1), goals, current)
        self.depth = self.depth + mask.long()
        self._top = torch.where(mask.unsqueeze(-1), goals, self._top)

    def pop_achieved(self, achieved_goal: torch.Tensor, goal_achieved: Callable, mask: torch.Tensor) -> torch.Tensor:
        """Pop, for each stack in ``mask``, every goal from the top down that ``achieved_goal[b]``
        achieves; returns how many were popped per stack."""
        hit = goal_achieved(achieved_goal.unsqueeze(1), self.goals)  # [B, C]
        # slot of the k-th goal from the top: depth - 1 - k (negative: below the bottom)
        slot = self.depth.unsqueeze(-1) - 1 - self._slots.unsqueeze(0)
        hits_from_top = torch.gather(hit, 1, slot.clamp(min=0)) & (slot >= 0)
        popped = hits_from_top.long().cumprod(-1).sum(-1) * mask.long()
        self.depth = self.depth - popped
        self._read_top()
        return popped

    def state_dict(self) -> dict:
        return {"goals": self.goals.clone(), "depth": self.depth.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.goals.copy_(state["goals"])
        self.depth.copy_(state["depth"])
        self._read_top()
