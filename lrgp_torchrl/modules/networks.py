"""Goal-conditioned networks: UVFA "concatenate" (thesis Section 2.3.1, Figure 2.3).

The state (``observation``), the goal (``desired_goal``) and, for critics, the ``action`` are
concatenated into one extended input and fed to a plain MLP (Appendix A: 4 x 128 hidden units,
ReLU, for every network). Each input is first scaled to [-1, 1] by its spec's bounds, in one fused
``addcmul`` over the concatenated vector; an input whose bound is infinite is left unscaled.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn
from torchrl.data import Unbounded

__all__ = ["GoalConditionedMLP", "ScaledTanh", "bounds_of"]


def bounds_of(spec, dim: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` of a spec as flat float tensors of its last dimension (``-inf, inf`` for an
    unbounded spec or dimension).

    TorchRL's ``Unbounded`` continuous spec carries a box too, whose bounds are the dtype's
    largest finite values (``+-3.4e38`` for float32), and a gymnasium ``Box(-inf, inf)`` may come
    through as such: read as bounds, they would scale an input by ``~3e-39``, i.e. to zero (every
    policy on PointMaze was blind to its own state that way). Bounds at the dtype's limit are
    therefore returned as infinite."""
    n = dim if dim is not None else int(spec.shape[-1]) if len(spec.shape) else 1
    unbounded = torch.full((n,), -float("inf")), torch.full((n,), float("inf"))
    if isinstance(spec, Unbounded):
        return unbounded
    space = getattr(spec, "space", None)
    if space is not None and hasattr(space, "low") and hasattr(space, "high"):
        low = torch.as_tensor(space.low, dtype=torch.float32).reshape(-1, n)[0].clone()
        high = torch.as_tensor(space.high, dtype=torch.float32).reshape(-1, n)[0].clone()
        limit = torch.finfo(torch.float32).max
        low = torch.where(low <= -limit, unbounded[0], low)
        high = torch.where(high >= limit, unbounded[1], high)
        return low, high
    return unbounded


class ScaledTanh(nn.Module):
    """``tanh`` mapped onto the box ``[low, high]`` (the output layer of a deterministic actor)."""

    def __init__(self, low, high):
        super().__init__()
        low = torch.as_tensor(low, dtype=torch.float32).flatten()
        high = torch.as_tensor(high, dtype=torch.float32).flatten()
        if low.shape != high.shape or not bool((high > low).all()) or not bool(torch.isfinite(high - low).all()):
            raise ValueError(f"ScaledTanh needs finite bounds with high > low, got low={low.tolist()} high={high.tolist()}")
        self.register_buffer("loc", (high + low) / 2)
        self.register_buffer("scale", (high - low) / 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.loc, torch.tanh(x), self.scale)


class GoalConditionedMLP(nn.Module):
    """UVFA "concatenate" MLP: ``F([s, g(, a)])`` (thesis Section 2.3.1).

    Args:
        observation_bounds, goal_bounds: ``(low, high)`` per input dimension (tensors or lists); an
            infinite bound leaves that dimension unscaled. Their lengths give the input sizes.
        out_features: size of the output.
        action_bounds: ``(low, high)`` of the action, for a critic ``Q(s, g, a)``; ``None`` for
            ``Q(s, g, .)`` heads and actors.
        hidden: hidden layer widths (thesis Appendix A: ``(128, 128, 128, 128)``).
        activation: activation class between layers.
        head: optional module applied to the output (e.g. :class:`ScaledTanh` or
            :class:`tensordict.nn.NormalParamExtractor`).

    ``forward(observation, desired_goal[, action])`` takes tensors with any leading batch dims.
    """

    def __init__(self, observation_bounds, goal_bounds, out_features: int, *, action_bounds=None,
                 hidden: Sequence[int] = (128, 128, 128, 128), activation: type[nn.Module] = nn.ReLU,
                 head: nn.Module | None = None):
        super().__init__()
        parts = [observation_bounds, goal_bounds] + ([action_bounds] if action_bounds is not None else [])
        lows, highs, sizes = [], [], []
        for name, (low, high) in zip(("observation", "goal", "action"), parts):
            low = torch.as_tensor(low, dtype=torch.float32).flatten()
            high = torch.as_tensor(high, dtype=torch.float32).flatten()
            if low.shape != high.shape or low.numel() == 0:
                raise ValueError(f"{name} bounds must be non-empty and of equal length, got {tuple(low.shape)} and {tuple(high.shape)}")
            if bool((high < low).any()):
                raise ValueError(f"{name} bounds have high < low: low={low.tolist()} high={high.tolist()}")
            lows.append(low), highs.append(high), sizes.append(low.numel())
        low, high = torch.cat(lows), torch.cat(highs)
        finite = torch.isfinite(low) & torch.isfinite(high) & (high > low)
        # x -> 2 (x - low) / (high - low) - 1  ==  x * scale + offset
        scale = torch.where(finite, 2.0 / (high - low), torch.ones_like(low))
        offset = torch.where(finite, -1.0 - low * scale, torch.zeros_like(low))
        self.register_buffer("scale", scale)
        self.register_buffer("offset", offset)
        self.in_sizes = tuple(sizes)
        hidden = tuple(int(h) for h in hidden)
        if not hidden or any(h < 1 for h in hidden):
            raise ValueError(f"hidden must be a non-empty sequence of positive widths, got {hidden}")
        if int(out_features) < 1:
            raise ValueError(f"out_features must be positive, got {out_features}")
        layers: list[nn.Module] = []
        width = sum(sizes)
        for h in hidden:
            layers += [nn.Linear(width, h), activation()]
            width = h
        layers.append(nn.Linear(width, int(out_features)))
        if head is not None:
            layers.append(head)
        self.net = nn.Sequential(*layers)

    def forward(self, observation: torch.Tensor, desired_goal: torch.Tensor, action: torch.Tensor | None = None):
        inputs = (observation, desired_goal) if action is None else (observation, desired_goal, action)
        if len(inputs) != len(self.in_sizes):
            raise TypeError(f"GoalConditionedMLP expects {len(self.in_sizes)} inputs, got {len(inputs)}")
        x = torch.cat(inputs, -1)
        if x.shape[-1] != self.scale.shape[0]:
            raise ValueError(f"GoalConditionedMLP: inputs of sizes {[t.shape[-1] for t in inputs]}, expected {list(self.in_sizes)}")
        return self.net(torch.addcmul(self.offset, x, self.scale))
