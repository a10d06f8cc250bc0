"""Goal and state spaces of goal environments (thesis Section 2.3, UMDPs; Section 5.1).

A :class:`Space` is the one home of what the rest of the package needs to know about a space
beyond its TorchRL spec: whether it is a grid of discrete cells (Simple MiniGrid) or a
continuous box (Pendulum), which dimensions are angles, and the tolerances that say when two
continuous points are "the same" (thesis eq. 5.2 and A.1). Goal achievement, reachability
look-ups, visited-goal histories and the discretisation of continuous goal proposals
(thesis Section 5.2) all read it.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import torch

__all__ = ["CellKeys", "Space", "normalize_angle"]


def normalize_angle(x: torch.Tensor) -> torch.Tensor:
    """Map angles to [-pi, pi) (the ``normalize`` of thesis eq. 5.2)."""
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


class CellKeys:
    """Flat keys (mixed radix, first dimension slowest) of the integer points of a box of cells
    ``low..high``: ``sum_i (x_i - low_i) stride_i``. Where every partial sum of that is an integer
    below 2^24 (exact in float32), a ``[N, d]`` float32 batch takes one matrix-vector product
    (``addmv``) and a cast: the same keys as the integer arithmetic, in two calls instead of four
    (keys are computed on every collector tick: the visited goals, the reachability table).
    Points must be integer points; the keys of points outside the box are unspecified."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        low, high = low.flatten().float(), high.flatten().float()
        #: cells per dimension
        self.cells = cells = tuple(int(n) for n in (high - low + 1).tolist())
        strides = [math.prod(cells[i + 1:]) for i in range(len(cells))]
        self.low, self.strides = low, torch.tensor(strides, dtype=torch.long, device=low.device)
        lows, highs = low.tolist(), high.tolist()
        offset = -sum(lo * s for lo, s in zip(lows, strides))
        largest = sum(max(abs(lo), abs(hi)) * s for lo, hi, s in zip(lows, highs, strides)) + abs(offset)
        self.exact_f32 = largest < 2 ** 24
        self.weights = self.strides.float()
        self.offset = torch.tensor(float(offset), device=low.device)

    def to(self, device) -> "CellKeys":
        out = copy.copy(self)
        out.low, out.strides, out.weights, out.offset = (t.to(device) for t in (self.low, self.strides, self.weights,
                                                                                 self.offset))
        return out

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self.exact_f32 and x.dim() == 2 and x.dtype == torch.float32 and x.device == self.weights.device:
            return torch.addmv(self.offset, x, self.weights).long()
        return ((x - self.low.to(x.device)).long() * self.strides.to(x.device)).sum(-1)


@dataclass
class Space:
    """A box ``[low, high]`` of ``dim`` dimensions, discrete (integer cells) or continuous.

    Args:
        low, high: per-dimension bounds (inclusive; for a discrete space the first and last cell).
        discrete: integer-valued points (cells ``low..high`` per dimension).
        tolerance: per-dimension tolerance of :meth:`same` for continuous spaces (thesis eq. 5.2).
        angle_dims: dimensions compared after :func:`normalize_angle` of their difference.
    """

    low: torch.Tensor
    high: torch.Tensor
    discrete: bool
    tolerance: torch.Tensor | None = None
    angle_dims: tuple[int, ...] = field(default_factory=tuple)

    def __post_init__(self):
        self.low = torch.as_tensor(self.low, dtype=torch.float32).flatten()
        self.high = torch.as_tensor(self.high, dtype=torch.float32).flatten()
        if self.low.shape != self.high.shape:
            raise ValueError(f"low {tuple(self.low.shape)} and high {tuple(self.high.shape)} differ in shape")
        self._dim = self.low.numel()  # an int: dim is read by every check of every look-up
        if not self.discrete:
            if self.tolerance is None:
                raise ValueError("a continuous Space needs a tolerance per dimension")
            self.tolerance = torch.as_tensor(self.tolerance, dtype=torch.float32).flatten().expand(self.dim).clone()
        self._angle_mask = torch.zeros(self.dim, dtype=torch.bool)
        self._angle_mask[list(self.angle_dims)] = True
        if self.discrete:  # cached: index() runs on every env step (visited goals, reachability)
            self._keys = CellKeys(self.low, self.high)

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def cells(self) -> tuple[int, ...]:
        """Number of cells per dimension (discrete spaces)."""
        self._require_discrete("cells")
        return self._keys.cells

    @property
    def n_cells(self) -> int:
        return math.prod(self.cells)

    def _require_discrete(self, what: str):
        if not self.discrete:
            raise TypeError(f"Space.{what} is defined for discrete spaces only")

    def to(self, device) -> "Space":
        self.low, self.high = self.low.to(device), self.high.to(device)
        if self.tolerance is not None:
            self.tolerance = self.tolerance.to(device)
        self._angle_mask = self._angle_mask.to(device)
        if self.discrete:
            self._keys = self._keys.to(device)
        return self

    def difference(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """``a - b`` per dimension, angle dimensions wrapped to [-pi, pi)."""
        d = a - b
        if self.angle_dims:
            d = torch.where(self._angle_mask.to(d.device), normalize_angle(d), d)
        return d

    def same(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Whether points ``a`` and ``b`` (broadcastable ``[..., dim]``) coincide: exact cells for a
        discrete space, every dimension within its tolerance for a continuous one."""
        if a.shape[-1] != self.dim or b.shape[-1] != self.dim:
            raise ValueError(f"expected points of dimension {self.dim}, got {a.shape[-1]} and {b.shape[-1]}")
        if self.discrete:
            return (a == b).all(-1)
        return (self.difference(a, b).abs() < self.tolerance.to(a.device)).all(-1)

    # --- discrete cells ----------------------------------------------------------------------
    def index(self, x: torch.Tensor) -> torch.Tensor:
        """Flat cell index (mixed radix, first dimension slowest) of integer points ``[..., dim]``."""
        self._require_discrete("index")
        return self._keys(x)

    def from_index(self, idx: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`index`."""
        self._require_discrete("from_index")
        cols = []
        idx = idx.long()
        for n in reversed(self.cells):
            cols.append(idx % n)
            idx = idx // n
        return torch.stack(cols[::-1], -1).float() + self.low.to(idx.device)

    def discretize(self, x: torch.Tensor) -> torch.Tensor:
        """Floor-and-clip a continuous point of ``[low, high + 1]`` to its cell (thesis Section 5.2,
        Appendix A: "discretized using the floor function")."""
        self._require_discrete("discretize")
        return torch.minimum(torch.maximum(torch.floor(x), self.low.to(x.device)), self.high.to(x.device))

    @property
    def continuous_low(self) -> torch.Tensor:
        """Lower bound of the continuous box a proposal is drawn from (cells are ``[x, x+1)``)."""
        return self.low

    @property
    def continuous_high(self) -> torch.Tensor:
        return self.high + 1 if self.discrete else self.high

    def to_continuous(self, x: torch.Tensor) -> torch.Tensor:
        """A continuous stand-in for a point: a cell's centre (discrete), the point itself otherwise."""
        return x + 0.5 if self.discrete else x

    def to_point(self, x: torch.Tensor) -> torch.Tensor:
        """A continuous proposal as a point of the space: its cell (discrete) or clipped to the box."""
        if self.discrete:
            return self.discretize(x)
        return torch.minimum(torch.maximum(x, self.low.to(x.device)), self.high.to(x.device))
