"""High-level transitions of LRGP (thesis Section 4.3.2, "Long-term reward estimation").

The high hierarchy only sees the first and last state of each run of the low agent. An episode
with runs ``s_0 -> s_1 -> ... -> s_n`` (its *run endpoints*) is expanded, following Hindsight
Action Transitions, into transitions whose action is the hindsight subgoal ``sgm(s_k)`` (what a
run reached, not what was proposed):

* every ``(i, k, j)`` with ``i < k < j <= n``: from ``s_i``, proposing ``sgm(s_k)``, towards
  ``sgm(s_j)``;
* and, with ``one_run_pairs`` (the thesis's Figure 4.1 example), every ``(i, i+1, i+1)``.

With ``next_run_subgoals`` (not the thesis) only the triples with ``k = i + 1`` are kept: every
hindsight subgoal is the end of the next run, one run from ``s_i``, as in HAC's hindsight action
transitions. The thesis's triples also teach that proposing ``sgm(s_k)`` several runs away costs
the same as proposing the next run's end (the recursion breaks it down); a test rule that pushes
only a subgoal one run away (``test_retry="direct"``) cannot use such a proposal. Measured on
PointMaze Medium (``env=pointmaze_medium``; docs/results.md, "PointMaze", "Medium").

For the thesis's three runs A->B->C->D that is 7 transitions, in the thesis's order
(A,B,B), (B,C,C), (C,D,D), (A,B,C), (B,C,D), (A,B,D), (A,C,D): rows are ordered by span ``j - i``,
then ``i``, then ``k``.

Two long-term reward estimators (the high-level short-term reward is -1 per proposal, gamma 1):

* ``"monte_carlo"``: reward is the empirical return ``-(j - i)``, ``terminated`` True (a stock
  TorchRL loss then regresses Q(s, a, g) to the return), ``next.observation = s_j``;
* ``"bellman"``: reward ``-(k - i)``, ``next.observation = s_k``, terminated iff ``k == j``,
  otherwise bootstrapped by the loss's own target ``r + max_a' Q(s_k, a', g)`` (gamma 1).

Special cases (Section 4.3.2 "Special Cases", Section 4.3.4): proposals equal to the goal being
pursued, already achieved by the current state, or never visited are not pushed and are stored as
:func:`penalty_transitions` with reward ``-(Hh + 1)``.

Runs that did not move the agent are skipped by the caller (the collector), not here.

:class:`HighLevelTransitionsTransform` offers the same expansion as a write-side replay-buffer
transform: a ``ReplayBuffer`` fed one episode's run endpoints (or a padded batch of episodes)
writes that episode's high-level transitions. It is how the training program writes its
high-level buffer: the collector extends it with the finished episodes' endpoints and with the
penalty transitions, which it passes through.
"""
from __future__ import annotations

import math
import operator
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase

from ._checks import check_counts
from ._write_side import WriteSideTransform
from ..choices import ESTIMATORS

__all__ = [
    "ESTIMATORS",
    "high_level_transitions",
    "batched_high_level_transitions",
    "penalty_transitions",
    "count_high_level_transitions",
    "HighLevelTransitionsTransform",
]



def count_high_level_transitions(n_runs: int, one_run_pairs: bool = True, next_run_subgoals: bool = False) -> int:
    """Number of high-level transitions an episode of ``n_runs`` runs yields (thesis Figure 5.6):
    ``C(n + 1, 3)`` triples ``i < k < j`` (``C(n, 2)`` with ``next_run_subgoals``: ``k = i + 1``
    only), plus ``n`` one-run pairs if ``one_run_pairs``."""
    try:
        n = operator.index(n_runs)
    except TypeError:
        raise TypeError(f"n_runs must be an integer, got {type(n_runs).__name__}") from None
    if n < 0:
        raise ValueError(f"n_runs must be >= 0, got {n}")
    triples = math.comb(n, 2) if next_run_subgoals else math.comb(n + 1, 3)
    return triples + (n if one_run_pairs else 0)


def _build_index_table(n_endpoints: int, one_run_pairs: bool, next_run_subgoals: bool = False) -> torch.Tensor:
    """``[T, 3]`` long table of ``(i, k, j)`` for episodes of up to ``n_endpoints - 1`` runs,
    ordered by span ``j - i``, then ``i``, then ``k``; ``next_run_subgoals`` keeps ``k = i + 1``."""
    ar = torch.arange(n_endpoints)
    triples = torch.combinations(ar, r=3)  # lexicographic (i, k, j), i < k < j
    if next_run_subgoals:
        triples = triples[triples[:, 1] == triples[:, 0] + 1]
    if one_run_pairs:
        i = ar[:-1]
        pairs = torch.stack([i, i + 1, i + 1], -1)
        triples = torch.cat([pairs, triples])
    span = triples[:, 2] - triples[:, 0]
    order = torch.sort(span, stable=True).indices  # pairs (span 1) come first, lexicographic kept
    return triples[order].contiguous()


_TABLES: dict = {}  # (L, one_run_pairs, next_run_subgoals, device) -> index table


def _index_table(n_endpoints: int, one_run_pairs: bool, device: torch.device,
                 next_run_subgoals: bool = False) -> torch.Tensor:
    """The cached :func:`_build_index_table` on ``device``."""
    key = (n_endpoints, bool(one_run_pairs), bool(next_run_subgoals), str(device))
    table = _TABLES.get(key)
    if table is None:
        table = _TABLES[key] = _build_index_table(n_endpoints, bool(one_run_pairs), bool(next_run_subgoals)).to(device)
    return table


def _check_estimator(estimator: str):
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; valid estimators are {', '.join(ESTIMATORS)}")


def _flag(m: int, value: bool | torch.Tensor, device) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value.reshape(m, 1).bool()
    return torch.full((m, 1), bool(value), dtype=torch.bool, device=device)


def _transitions(observation, action, desired_goal, next_observation, reward, terminated) -> TensorDict:
    m = observation.shape[0]
    device = observation.device
    terminated = _flag(m, terminated, device)
    truncated = _flag(m, False, device)
    return TensorDict(
        {
            "observation": observation,
            "action": action,
            "desired_goal": desired_goal,
            "next": {
                "observation": next_observation,
                "desired_goal": desired_goal,
                "reward": reward.reshape(m, 1).to(torch.float32),
                "terminated": terminated,
                "truncated": truncated,
                "done": terminated | truncated,
            },
        },
        batch_size=[m],
        device=device,
    )


def _endpoint_tensors(endpoints: TensorDictBase, batch_ndim: int):
    if not isinstance(endpoints, TensorDictBase):
        raise TypeError(f"endpoints must be a TensorDict, got {type(endpoints).__name__}")
    if endpoints.batch_dims != batch_ndim:
        shape = "[n+1]" if batch_ndim == 1 else "[E, L]"
        raise ValueError(f"endpoints must have batch size {shape}, got {tuple(endpoints.batch_size)}")
    missing = [k for k in ("observation", "achieved_goal") if k not in endpoints.keys()]
    if missing:
        raise KeyError(f"endpoints lack key(s) {missing}: run endpoints need 'observation' and 'achieved_goal'")
    obs, goal = endpoints.get("observation"), endpoints.get("achieved_goal")
    for name, x in (("observation", obs), ("achieved_goal", goal)):
        if x.ndim != batch_ndim + 1:
            raise ValueError(
                f"endpoints[{name!r}] must be {batch_ndim + 1}-D (batch dims + feature), got {tuple(x.shape)}"
            )
    if endpoints.batch_size[-1] < 1:
        raise ValueError("endpoints must hold at least one state (the episode start)")
    return obs, goal


def batched_high_level_transitions(
    endpoints: TensorDictBase,
    n_runs: torch.Tensor,
    estimator: str = "monte_carlo",
    one_run_pairs: bool = True,
    next_run_subgoals: bool = False,
) -> TensorDict:
    """High-level transitions of many episodes at once (see the module docstring).

    Args:
        endpoints: ``[E, L]`` padded run endpoints with ``observation`` ``[E, L, ds]`` and
            ``achieved_goal`` ``[E, L, dg]``; episode ``e`` uses endpoints ``0..n_runs[e]``.
        n_runs: ``[E]`` integer number of runs per episode, in ``0..L-1``.
        estimator: ``"monte_carlo"`` or ``"bellman"``.
        one_run_pairs: also emit ``(i, i+1, i+1)``.
        next_run_subgoals: only the triples with ``k = i + 1`` (see the module docstring).

    Returns:
        A ``[M]`` TensorDict equal to the concatenation, episode by episode, of
        :func:`high_level_transitions` of each episode.
    """
    _check_estimator(estimator)
    obs, goal = _endpoint_tensors(endpoints, 2)
    n_episodes, n_endpoints = endpoints.batch_size
    n_runs = check_counts("n_runs", n_runs, n_episodes, n_endpoints - 1, obs.device)

    # the rows of the table for L endpoints with j <= m are, in the same order, the table for m + 1
    # endpoints (restricting a stable sort keeps it sorted), so any table of at least the batch's
    # longest episode gives the same rows: not all C(L, 3) of the longest possible one (on FourRooms
    # 15x15, L = 121: 0.29 M rows; docs/speed.md has the time saved). Sizes are rounded up to a power of two, so that about log2(L) + 1
    # tables are cached (one per size would be C(L + 1, 4) rows, 0.2 GB for L = 121)
    longest = int(n_runs.max()) if n_episodes else 0
    table = _index_table(min(n_endpoints, 1 << longest.bit_length()), one_run_pairs, obs.device,
                         next_run_subgoals)  # [T, 3]
    valid = table[:, 2].unsqueeze(0) <= n_runs.unsqueeze(1)  # [E, T]
    e, t = valid.nonzero(as_tuple=True)  # episode-major, table order within an episode
    i, k, j = table[t].unbind(-1)

    if estimator == "monte_carlo":
        reward = -(j - i)
        next_obs = obs[e, j]
        terminated = True
    else:  # bellman
        reward = -(k - i)
        next_obs = obs[e, k]
        terminated = k == j
    return _transitions(obs[e, i], goal[e, k], goal[e, j], next_obs, reward, terminated)


def high_level_transitions(
    endpoints: TensorDictBase, estimator: str = "monte_carlo", one_run_pairs: bool = True,
    next_run_subgoals: bool = False,
) -> TensorDict:
    """High-level transitions of one episode from its ``[n+1]`` run endpoints (``observation``
    ``[n+1, ds]``, ``achieved_goal`` ``[n+1, dg]``); see the module docstring. Pure function."""
    _check_estimator(estimator)
    _endpoint_tensors(endpoints, 1)
    n = endpoints.batch_size[0] - 1
    n_runs = torch.tensor([n], dtype=torch.long, device=endpoints.get("observation").device)
    return batched_high_level_transitions(endpoints.unsqueeze(0), n_runs, estimator, one_run_pairs, next_run_subgoals)


def penalty_transitions(
    observation: torch.Tensor, proposal: torch.Tensor, desired_goal: torch.Tensor, penalty: float
) -> TensorDict:
    """Penalised proposals (thesis Section 4.3.2 "Special Cases", Section 4.3.4): a proposal
    equal to the goal being pursued, already achieved by the current state, or never visited is
    not pushed but stored as ``(s, proposal, penalty, s, g)`` with ``terminated`` True. The thesis
    uses ``penalty = -(Hh + 1)``.

    Args:
        observation: ``[P, ds]`` states at proposal time.
        proposal: ``[P, dg]`` the penalised proposals (the action).
        desired_goal: ``[P, dg]`` the goal that was being pursued (top of the goal stack).
        penalty: the reward.
    """
    for name, x in (("observation", observation), ("proposal", proposal), ("desired_goal", desired_goal)):
        if not isinstance(x, torch.Tensor) or x.ndim != 2:
            raise ValueError(f"{name} must be a 2-D tensor [P, dim], got {getattr(x, 'shape', type(x).__name__)}")
    p = observation.shape[0]
    if proposal.shape[0] != p or desired_goal.shape[0] != p:
        raise ValueError(
            f"observation, proposal and desired_goal must share P: got {observation.shape[0]}, "
            f"{proposal.shape[0]}, {desired_goal.shape[0]}"
        )
    if proposal.shape[1] != desired_goal.shape[1]:
        raise ValueError(f"proposal dim {proposal.shape[1]} differs from desired_goal dim {desired_goal.shape[1]}")
    penalty = float(penalty)
    if not math.isfinite(penalty):
        raise ValueError(f"penalty must be finite, got {penalty}")
    reward = torch.full((p, 1), penalty, dtype=torch.float32, device=observation.device)
    return _transitions(observation, proposal, desired_goal, observation.clone(), reward, True)


class HighLevelTransitionsTransform(WriteSideTransform):
    """The high-level transition expansion (thesis Section 4.3.2) as a write-side replay-buffer
    transform (docs/design.md: "ReplayBuffers with HER and LRGP high-level transforms"); the
    training program's high-level buffer carries one, and the
    :class:`~lrgp_torchrl.collectors.HierarchicalCollector` writes through it.

    ``ReplayBuffer(storage=LazyTensorStorage(N), transform=HighLevelTransitionsTransform())``:
    ``rb.extend(endpoints)`` with one episode's run endpoints (``[n+1]``, ``observation`` and
    ``achieved_goal``) writes its :func:`high_level_transitions` (``[M]``), which a stock
    SACLoss / TD3Loss / DDPGLoss / DQNLoss samples and trains on unchanged. A padded batch of
    episodes ``[E, L]`` needs a boolean ``mask_key`` entry ``[E, L]`` that is True on each
    episode's endpoints ``0..n_e`` (a prefix of its row, as ``torchrl``'s ``split_trajectories``
    marks padded trajectories), and writes the episodes' transitions one episode after the other
    (:func:`batched_high_level_transitions`). Complete transitions (a TensorDict with a ``"next"``
    entry, e.g. :func:`penalty_transitions`) are written as they are, so that one buffer takes both.

    ``goal_to_action``: how the high agent's loss reads a proposed goal (the ``"action"`` of every
    row written, expanded or complete), e.g. :meth:`~lrgp_torchrl.modules.GoalProposer.goal_to_action`
    (a cell index for DDQN, the goal scaled to the action box otherwise); None writes goals as they
    are. A collector given a buffer whose transform has none sets it to its high agent's.

    It works as :class:`~lrgp_torchrl.data.HERTransform` does: ``ReplayBuffer.extend`` writes what
    ``inv`` returns, whose batch size may differ from the input's, and ``None`` (an episode of
    fewer runs than one transition needs) writes nothing. Use ``extend``, not ``add``; in a
    ``Compose`` put it first. Sampling is untouched. The transform holds no state: every call
    is one complete episode (or batch of them). Write side, not sample side: the expansion needs a
    finished episode's endpoints, and what it writes are plain transitions that any sampler and
    stock loss read; at sample time it would have to find episode boundaries in a flat storage.

    Args:
        estimator: ``"monte_carlo"`` (the thesis's choice) or ``"bellman"``.
        one_run_pairs: also emit the one-run transitions ``(i, i+1, i+1)`` (the thesis; the
            author's code: ``False``).
        mask_key: the key of the valid-endpoint mask of a padded ``[E, L]`` batch.
        goal_to_action: maps goals ``[M, goal_dim]`` to the high agent's actions, or None.
        next_run_subgoals: only the hindsight subgoals one run away (``k = i + 1``; see the module
            docstring).
    """

    def __init__(self, estimator: str = "monte_carlo", one_run_pairs: bool = True, mask_key="mask",
                 goal_to_action: Callable[[torch.Tensor], torch.Tensor] | None = None,
                 next_run_subgoals: bool = False):
        _check_estimator(estimator)
        if goal_to_action is not None and not callable(goal_to_action):
            raise TypeError(f"goal_to_action must be callable or None, got {type(goal_to_action).__name__}")
        super().__init__()
        self.estimator, self.one_run_pairs, self.mask_key = estimator, bool(one_run_pairs), mask_key
        self.goal_to_action = goal_to_action
        self.next_run_subgoals = bool(next_run_subgoals)

    def _write(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not isinstance(tensordict, TensorDictBase):
            raise TypeError(f"expected a TensorDict of run endpoints, got {type(tensordict).__name__}")
        if "next" in tensordict.keys():
            out = tensordict  # complete transitions (penalties): written as they are
        elif tensordict.batch_dims == 1:
            out = high_level_transitions(tensordict, self.estimator, self.one_run_pairs, self.next_run_subgoals)
        elif tensordict.batch_dims == 2:
            out = batched_high_level_transitions(tensordict, self._n_runs(tensordict), self.estimator,
                                                 self.one_run_pairs, self.next_run_subgoals)
        else:
            raise ValueError("run endpoints must have batch size [n+1] (one episode) or [E, L] (a padded batch "
                             f"with a {self.mask_key!r} mask), got {tuple(tensordict.batch_size)}")
        if self.goal_to_action is not None and out.batch_size[0]:
            out.set("action", self.goal_to_action(out.get("action")))
        return out

    def _n_runs(self, endpoints: TensorDictBase) -> torch.Tensor:
        mask = endpoints.get(self.mask_key, None)
        if mask is None:
            raise KeyError(f"a padded batch of run endpoints [E, L] needs a boolean {self.mask_key!r} entry [E, L] "
                           "marking each episode's endpoints (pass one episode [n+1] to do without)")
        if mask.dtype != torch.bool or mask.shape != endpoints.batch_size:
            raise ValueError(f"{self.mask_key!r} must be a bool tensor of shape {tuple(endpoints.batch_size)}, got "
                             f"{mask.dtype} {tuple(mask.shape)}")
        counts = mask.sum(-1)
        prefix = torch.arange(mask.shape[-1], device=mask.device) < counts.unsqueeze(-1)
        if not torch.equal(prefix, mask):
            raise ValueError(f"{self.mask_key!r} must mark a prefix of each row (endpoints 0..n of an episode, then "
                             "padding)")
        if bool((counts < 1).any()):
            raise ValueError(f"every episode needs at least its start state: a row of {self.mask_key!r} is all False")
        return counts - 1
