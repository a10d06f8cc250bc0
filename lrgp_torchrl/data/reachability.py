"""The is reachable function of LRGP (thesis Section 4.3.3, Appendix A eq. A.1).

``is_reachable(s, g)`` predicts whether the low agent reaches goal ``g`` from state ``s`` within
one run (at most Hl steps); when it says no, the high agent is asked for a closer subgoal.

Data gathering (Figure 4.2): a run over states A, B, C, D proves, by the triangular inequation,
every ordered pair (A, sgm(B)), (A, sgm(C)), (A, sgm(D)), (B, sgm(C)), (B, sgm(D)), (C, sgm(D))
reachable: :func:`run_reachable_pairs`. A run that missed its goal G only says that G was not
reached from A (a "negative", used by the MLP version only).

Two implementations, both with the thesis's epsilon-greedy look-up (True with probability
epsilon regardless of the data, for exploration):

* :class:`TabularReachability` (the thesis's choice, "dramatically better"): a pair is reachable
  if it has been seen. Exact look-up for discrete spaces (Simple MiniGrid, :class:`CellTable`);
  for continuous ones eq. A.1: some stored pair has every dimension of the state and of the goal
  within the spaces' tolerances, angle differences normalised to [-pi, pi)
  (:class:`ToleranceTable`, a FIFO of 1e5 entries in the thesis).
* :class:`MLPReachability`: a binary classifier trained on the positive pairs and on negatives
  (run start, proposed goal) of failed runs, class-balanced.

:class:`CellTable` and :class:`ToleranceTable` (:mod:`lrgp_torchrl.data.lookup_tables`) are the
tables behind the tabular version and the visited-goal history (Section 4.3.4). What the collector
and the training loop need of any reachability function is :class:`Reachability`.
"""
from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDict
from torch import nn

from lrgp_torchrl.envs.goal_space import CellKeys, Space

from ._checks import check_counts
from .lookup_tables import (BACKENDS, DENSE_MAX_KEYS, CellTable, ToleranceTable, check_points, epsilon_greedy,
                            in_space, on_cells, on_device)

__all__ = [
    "Reachability",
    "run_reachable_pairs",
    "CellTable",
    "ToleranceTable",
    "TabularReachability",
    "MLPReachability",
    "DENSE_MAX_KEYS",
]



# --- helpers ---------------------------------------------------------------------------------
def _check_pairs(states, goals, state_dim, goal_dim):
    check_points(states, state_dim, "states")
    check_points(goals, goal_dim, "goals")
    if states.shape[0] != goals.shape[0]:
        raise ValueError(f"states and goals must pair up: got {states.shape[0]} states and {goals.shape[0]} goals")


def _joint_space(state_space: Space, goal_space: Space) -> Space:
    """The space of concatenated (state, goal) keys; discrete dims get tolerance 0.5 (an exact
    match of integer points)."""
    def tol(space):
        return torch.full((space.dim,), 0.5) if space.discrete else space.tolerance.cpu()

    ds = state_space.dim
    angle_dims = tuple(state_space.angle_dims) + tuple(ds + a for a in goal_space.angle_dims)
    return Space(
        low=torch.cat([state_space.low.cpu(), goal_space.low.cpu()]),
        high=torch.cat([state_space.high.cpu(), goal_space.high.cpu()]),
        discrete=False,
        tolerance=torch.cat([tol(state_space), tol(goal_space)]),
        angle_dims=angle_dims,
    )


_PAIR_TABLES: dict = {}


def _pair_table(n_states: int, device) -> torch.Tensor:
    """Cached ``[T, 2]`` table of ``(a, b)``, ``a < b < n_states``, row-major."""
    key = (n_states, str(device))
    if key not in _PAIR_TABLES:
        _PAIR_TABLES[key] = torch.triu_indices(n_states, n_states, offset=1).T.contiguous().to(device)
    return _PAIR_TABLES[key]


def run_reachable_pairs(
    run_states: torch.Tensor, run_goals: torch.Tensor, run_lengths: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reachable (state, goal) pairs proven by runs (thesis Section 4.3.3, Figure 4.2).

    Args:
        run_states: ``[E, L, ds]`` padded states of E runs, the run start first.
        run_goals: ``[E, L, dg]`` their achieved goals ``sgm(s)``.
        run_lengths: ``[E]`` number of steps of each run (run ``e`` has states
            ``0..run_lengths[e]``), in ``0..L-1``.

    Returns:
        ``(states [P, ds], goals [P, dg])``: every ``(s_a, sgm(s_b))`` with ``a < b`` of each run,
        run by run, ``(a, b)`` in row-major order (A..D gives 6 pairs).
    """
    for name, x in (("run_states", run_states), ("run_goals", run_goals)):
        if not isinstance(x, torch.Tensor) or x.ndim != 3:
            raise ValueError(f"{name} must be a 3-D tensor [E, L, dim], got {getattr(x, 'shape', type(x).__name__)}")
    if run_states.shape[:2] != run_goals.shape[:2]:
        raise ValueError(
            f"run_states {tuple(run_states.shape)} and run_goals {tuple(run_goals.shape)} differ in [E, L]"
        )
    n_runs, n_states = run_states.shape[:2]
    run_lengths = check_counts("run_lengths", run_lengths, n_runs, n_states - 1, run_states.device)
    table = _pair_table(n_states, run_states.device)
    valid = table[:, 1].unsqueeze(0) <= run_lengths.unsqueeze(1)  # [E, T]
    e, t = valid.nonzero(as_tuple=True)
    a, b = table[t].unbind(-1)
    return run_states[e, a], run_goals[e, b]


# --- the is reachable function ---------------------------------------------------------------
@runtime_checkable
class Reachability(Protocol):
    """What the hierarchical collector and the training loop use of an is reachable function
    (thesis Section 4.3.3): look-ups, positive pairs of runs, negatives of failed runs (used only
    where ``learns_from_negatives``), training (``update``, a no-op for tables), and state."""

    #: whether ``add_negative`` and ``update`` do anything (a learned classifier)
    learns_from_negatives: bool

    def query(self, states: torch.Tensor, goals: torch.Tensor, epsilon: float = 0.0,
              generator: torch.Generator | None = None) -> torch.Tensor: ...

    def add(self, states: torch.Tensor, goals: torch.Tensor) -> None: ...

    def add_negative(self, states: torch.Tensor, goals: torch.Tensor) -> None: ...

    def update(self, n_batches: int = 1, batch_size: int = 256) -> float: ...

    def __len__(self) -> int: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class TabularReachability:
    """Tabular is reachable (thesis Section 4.3.3): a (state, goal) pair is reachable if it has
    been seen in a run. Exact look-up for discrete state and goal spaces (a :class:`CellTable`
    over (state cell, goal cell) keys, ``backend`` "auto"/"dense"/"sorted"); eq. A.1 otherwise (a
    :class:`ToleranceTable` over concatenated (state, goal) points, a FIFO of ``capacity``
    entries; the thesis uses 1e5). Only positive pairs are stored.

    ``add_negative`` and ``update`` exist so that it is interchangeable with
    :class:`MLPReachability` (both are :class:`Reachability`); the tabular method needs neither
    negatives nor training.
    """

    learns_from_negatives = False

    def __init__(self, state_space: Space, goal_space: Space, capacity: int | None = None, device="cpu",
                 backend: str = "auto"):
        self.state_space, self.goal_space = state_space, goal_space
        self.device = torch.device(device)
        self.discrete = state_space.discrete and goal_space.discrete
        if self.discrete:
            # (state, goal) as one point of the joint cell grid: one validity check and one key
            # computation per query (queried on every collector tick)
            cells = state_space.cells + goal_space.cells
            n_keys = math.prod(cells)
            if n_keys >= 2**62:
                raise ValueError(f"{n_keys} (state cell, goal cell) keys overflow int64")
            self._table = CellTable(n_keys, capacity, backend, device)
            self._joint_low = torch.cat([state_space.low, goal_space.low]).to(self.device)
            self._joint_high = torch.cat([state_space.high, goal_space.high]).to(self.device)
            self._joint_keys = CellKeys(self._joint_low, self._joint_high)
        else:
            if backend not in BACKENDS:
                raise ValueError(f"unknown backend {backend!r}; valid backends are {', '.join(BACKENDS)}")
            self._table = ToleranceTable(_joint_space(state_space, goal_space), capacity, device)

    def __len__(self) -> int:
        """Number of entries: distinct pairs (discrete), stored pairs (continuous)."""
        return len(self._table)

    def _keys(self, pairs: torch.Tensor) -> torch.Tensor:
        """Cell keys of concatenated (state, goal) integer points ``[P, ds + dg]`` (mixed radix on the
        joint grid: the state's cell index times the goal cells, plus the goal's)."""
        return self._joint_keys(pairs)

    def add(self, states: torch.Tensor, goals: torch.Tensor):
        """Store reachable pairs ``states [P, ds]``, ``goals [P, dg]`` (e.g. from
        :func:`run_reachable_pairs`)."""
        _check_pairs(states, goals, self.state_space.dim, self.goal_space.dim)
        states, goals = on_device(states, self.device), on_device(goals, self.device)
        if self.discrete:
            x = torch.cat([states, goals], -1)
            # one check of the joint points; the per-part checks only to name the error
            if not bool(on_cells(x, self._joint_low, self._joint_high).all()):
                for name, space, part in (("states", self.state_space, states), ("goals", self.goal_space, goals)):
                    if not bool(in_space(space, part).all()):
                        raise ValueError(f"{name} must be integer points of their discrete space")
            self._table.add(self._keys(x))
        else:
            self._table.add(torch.cat([states, goals], -1))

    def add_negative(self, states: torch.Tensor, goals: torch.Tensor):
        """No-op: the tabular method stores positive pairs only."""
        _check_pairs(states, goals, self.state_space.dim, self.goal_space.dim)

    def update(self, n_batches: int = 1, batch_size: int = 256) -> float:
        """No-op (nothing to train); returns 0.0."""
        return 0.0

    def query(self, states: torch.Tensor, goals: torch.Tensor, epsilon: float = 0.0,
              generator: torch.Generator | None = None) -> torch.Tensor:
        """``[Q]`` bool: is each goal reachable from its state (True with probability
        ``epsilon`` regardless)."""
        _check_pairs(states, goals, self.state_space.dim, self.goal_space.dim)
        out_device = states.device
        states, goals = on_device(states, self.device), on_device(goals, self.device)
        if self.discrete:
            x = torch.cat([states, goals], -1)
            valid = on_cells(x, self._joint_low, self._joint_high)
            found = self._table.contains_valid(torch.where(valid, self._keys(x), 0)) & valid
        else:
            found = self._table.contains(torch.cat([states, goals], -1))
        return on_device(epsilon_greedy(found, epsilon, generator), out_device)

    def state_dict(self) -> dict:
        return {"table": self._table.state_dict()}

    def load_state_dict(self, state: dict):
        self._table.load_state_dict(state["table"])


class MLPReachability:
    """Is reachable as a binary classifier (thesis Section 4.3.3, the alternative to the table):
    an MLP on (state, goal) trained with BCE on the positive pairs of runs and on negatives
    (run start, proposed goal) of runs that missed their goal; each batch takes half its samples
    from each class (the classes are very imbalanced). ``query`` thresholds the probability at 0.5.

    Inputs are encoded per dimension: angle dimensions as (cos, sin), bounded dimensions scaled
    to [-1, 1], others raw. Data live in two torchrl ``ReplayBuffer``\\ s of ``capacity`` pairs
    each (on a ``LazyTensorStorage``: :class:`~lrgp_torchrl.data.GatherTensorStorage`).
    """

    #: the collector feeds it the (start, goal) of runs that missed their goal
    learns_from_negatives = True

    def __init__(self, state_space: Space, goal_space: Space, hidden=(128, 128), lr: float = 3e-4,
                 capacity: int = 100_000, device="cpu"):
        from torchrl.data import ReplayBuffer
        from torchrl.modules import MLP

        from .storage import GatherTensorStorage

        self.state_space, self.goal_space = state_space, goal_space
        self.device = torch.device(device)
        joint = _joint_space(state_space, goal_space)
        angle = torch.zeros(joint.dim, dtype=torch.bool)
        angle[list(joint.angle_dims)] = True
        bounded = torch.isfinite(joint.low) & torch.isfinite(joint.high) & (joint.high > joint.low) & ~angle
        self._angle, self._bounded = angle.to(self.device), bounded.to(self.device)
        self._low, self._high = joint.low.to(self.device), joint.high.to(self.device)
        in_features = joint.dim + int(angle.sum())
        self.network = MLP(in_features=in_features, out_features=1, num_cells=list(hidden),
                           activation_class=nn.ReLU, device=self.device)
        self.optimizer = torch.optim.Adam(self.network.parameters(), lr=lr)
        self._positives = ReplayBuffer(storage=GatherTensorStorage(capacity, device=self.device))
        self._negatives = ReplayBuffer(storage=GatherTensorStorage(capacity, device=self.device))

    def __len__(self) -> int:
        """Number of stored positive pairs."""
        return len(self._positives)

    def _encode(self, states, goals) -> torch.Tensor:
        x = torch.cat([states, goals], -1).to(self.device, torch.float32)
        scaled = torch.where(self._bounded, 2 * (x - self._low) / (self._high - self._low) - 1, x)
        scaled = torch.where(self._angle, torch.cos(x), scaled)
        return torch.cat([scaled, torch.sin(x[:, self._angle])], -1)

    def _store(self, buffer, states, goals):
        _check_pairs(states, goals, self.state_space.dim, self.goal_space.dim)
        if states.shape[0]:
            buffer.extend(TensorDict({"state": states.to(self.device, torch.float32),
                                      "goal": goals.to(self.device, torch.float32)}, [states.shape[0]]))

    def add(self, states: torch.Tensor, goals: torch.Tensor):
        """Store positive (reachable) pairs."""
        self._store(self._positives, states, goals)

    def add_negative(self, states: torch.Tensor, goals: torch.Tensor):
        """Store negative pairs: (run start, proposed goal) of runs that missed their goal."""
        self._store(self._negatives, states, goals)

    def update(self, n_batches: int = 1, batch_size: int = 256) -> float:
        """``n_batches`` Adam steps of class-balanced BCE; returns the mean loss (nan without data)."""
        buffers = [(rb, label) for rb, label in ((self._positives, 1.0), (self._negatives, 0.0)) if len(rb)]
        if not buffers:
            return float("nan")
        per_class = max(1, batch_size // len(buffers))
        losses = []
        for _ in range(n_batches):
            loss = 0.0
            for rb, label in buffers:
                batch = rb.sample(per_class)
                logits = self.network(self._encode(batch["state"], batch["goal"])).squeeze(-1)
                loss = loss + nn.functional.binary_cross_entropy_with_logits(logits, torch.full_like(logits, label))
            loss = loss / len(buffers)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            losses.append(loss.detach())
        return torch.stack(losses).mean().item()

    @torch.no_grad()
    def query(self, states: torch.Tensor, goals: torch.Tensor, epsilon: float = 0.0,
              generator: torch.Generator | None = None) -> torch.Tensor:
        """``[Q]`` bool: predicted probability > 0.5 (True with probability ``epsilon`` regardless)."""
        _check_pairs(states, goals, self.state_space.dim, self.goal_space.dim)
        found = self.network(self._encode(states, goals)).squeeze(-1) > 0
        return epsilon_greedy(found, epsilon, generator).to(states.device)

    def state_dict(self) -> dict:
        return {"network": self.network.state_dict(), "optimizer": self.optimizer.state_dict(),
                "positives": self._positives.state_dict(), "negatives": self._negatives.state_dict()}

    def load_state_dict(self, state: dict):
        self.network.load_state_dict(state["network"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._positives.load_state_dict(state["positives"])
        self._negatives.load_state_dict(state["negatives"])
