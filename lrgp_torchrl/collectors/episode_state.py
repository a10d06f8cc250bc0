"""The state of the B episodes in progress in the hierarchical collector (thesis Algorithm 4.1).

Everything the collector carries from one tick to the next, besides the goal stack
(:class:`~lrgp_torchrl.collectors.goal_stack.GoalStack`) and the envs' observations: per env,
whether an episode and a low-level run are in progress, the episode's counters, the states of the
current run (for its reachable pairs, Section 4.3.3, Figure 4.2) and the episode's run endpoints
(for the high-level transition expansion, Section 4.3.2). All fields are tensors with the env
batch as their first dimension, updated with masks (no loops over envs).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import torch

__all__ = ["EpisodeState"]


@dataclass
class EpisodeState:
    """Per-env state of B episodes in progress (all tensors ``[B, ...]``)."""

    #: an episode is in progress (bool)
    alive: torch.Tensor
    #: a low-level run towards the top goal is in progress (bool)
    in_run: torch.Tensor
    #: goal proposals asked for this episode (including the last, unanswered one past Hh)
    proposals: torch.Tensor
    #: low-level actions taken this episode
    steps: torch.Tensor
    #: runs ended this episode, and how many of them reached their goal
    runs: torch.Tensor
    run_successes: torch.Tensor
    #: actions of the current run, and its forward moves (``run_limit="forward"``)
    run_len: torch.Tensor
    run_forward: torch.Tensor
    #: the current run's states and achieved goals, its start at index 0 (``[B, run_cap + 1, d]``)
    run_obs: torch.Tensor
    run_ag: torch.Tensor
    #: run endpoints kept this episode (runs that moved the agent), after the start at index 0
    n_endpoints: torch.Tensor
    #: the episode's start and run endpoints (``[B, max_episode_steps + 1, d]``)
    end_obs: torch.Tensor
    end_ag: torch.Tensor
    #: evaluation: the next proposal is drawn with noise (a retry after a penalised one)
    noise: torch.Tensor

    @classmethod
    def empty(cls, batch: int, obs_dim: int, goal_dim: int, run_capacity: int, max_endpoints: int,
              device="cpu") -> "EpisodeState":
        """No episode in progress; room for runs of ``run_capacity`` actions and episodes of
        ``max_endpoints`` runs."""
        def zeros(*shape, dtype=torch.long):
            return torch.zeros(*shape, dtype=dtype, device=device)

        return cls(
            alive=zeros(batch, dtype=torch.bool), in_run=zeros(batch, dtype=torch.bool),
            proposals=zeros(batch), steps=zeros(batch), runs=zeros(batch), run_successes=zeros(batch),
            run_len=zeros(batch), run_forward=zeros(batch),
            run_obs=zeros(batch, run_capacity + 1, obs_dim, dtype=torch.float32),
            run_ag=zeros(batch, run_capacity + 1, goal_dim, dtype=torch.float32),
            n_endpoints=zeros(batch),
            end_obs=zeros(batch, max_endpoints + 1, obs_dim, dtype=torch.float32),
            end_ag=zeros(batch, max_endpoints + 1, goal_dim, dtype=torch.float32),
            noise=zeros(batch, dtype=torch.bool),
        )

    def start_episodes(self, mask: torch.Tensor, obs: torch.Tensor, achieved_goal: torch.Tensor) -> None:
        """New episodes in the envs of ``mask``, starting from ``obs`` / ``achieved_goal``."""
        for name in ("proposals", "steps", "runs", "run_successes", "n_endpoints"):
            value = getattr(self, name)
            setattr(self, name, torch.where(mask, torch.zeros_like(value), value))
        self.in_run = self.in_run & ~mask
        self.alive = self.alive | mask
        self.noise = self.noise & ~mask
        m = mask.unsqueeze(-1)
        self.end_obs[:, 0] = torch.where(m, obs, self.end_obs[:, 0])
        self.end_ag[:, 0] = torch.where(m, achieved_goal, self.end_ag[:, 0])

    def start_runs(self, mask: torch.Tensor, obs: torch.Tensor, achieved_goal: torch.Tensor) -> None:
        """New low-level runs in the envs of ``mask``, starting from ``obs`` / ``achieved_goal``."""
        self.in_run = self.in_run | mask
        self.run_len = torch.where(mask, torch.zeros_like(self.run_len), self.run_len)
        self.run_forward = torch.where(mask, torch.zeros_like(self.run_forward), self.run_forward)
        m = mask.unsqueeze(-1)
        self.run_obs[:, 0] = torch.where(m, obs, self.run_obs[:, 0])
        self.run_ag[:, 0] = torch.where(m, achieved_goal, self.run_ag[:, 0])

    def record_step(self, acting: torch.Tensor, rows: torch.Tensor, obs: torch.Tensor,
                    achieved_goal: torch.Tensor, forward: torch.Tensor | None = None) -> None:
        """One low-level action in the envs of ``acting``, which reached ``obs`` / ``achieved_goal``
        (``forward``: which of those actions were forward moves).

        Envs not ``acting`` must not be in a run (the collector's case: an env acts exactly when its
        episode and a run are in progress): their rows are written too, into the slot of their
        last run's end, which no one reads before their next run starts (one write per tensor
        instead of a read, a select and a write)."""
        self.steps = self.steps + acting  # long + bool
        self.run_len = self.run_len + acting
        if forward is not None:
            self.run_forward = self.run_forward + (acting & forward)
        idx = self.run_len.clamp(max=self.run_obs.shape[1] - 1)
        self.run_obs[rows, idx] = obs
        self.run_ag[rows, idx] = achieved_goal

    def end_runs(self, run_end: torch.Tensor, reached: torch.Tensor, keep: torch.Tensor, rows: torch.Tensor,
                 obs: torch.Tensor, achieved_goal: torch.Tensor) -> None:
        """The runs of ``run_end`` ended (``reached``: their goal); those in ``keep`` add their end
        state ``obs`` / ``achieved_goal`` to the episode's run endpoints."""
        self.runs = self.runs + run_end.long()
        self.run_successes = self.run_successes + (run_end & reached).long()
        self.n_endpoints = self.n_endpoints + keep.long()
        n = self.n_endpoints.clamp(max=self.end_obs.shape[1] - 1)
        k = keep.unsqueeze(-1)
        self.end_obs[rows, n] = torch.where(k, obs, self.end_obs[rows, n])
        self.end_ag[rows, n] = torch.where(k, achieved_goal, self.end_ag[rows, n])
        self.in_run = self.in_run & ~run_end

    def state_dict(self) -> dict[str, torch.Tensor]:
        """A copy of every field, by name (what a checkpoint stores)."""
        return {f.name: getattr(self, f.name).clone() for f in fields(self)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        names = {f.name for f in fields(self)}
        if set(state) != names:
            raise KeyError(f"episode state fields differ: missing {sorted(names - set(state))}, "
                           f"unknown {sorted(set(state) - names)}")
        for name, value in state.items():
            setattr(self, name, value.clone())
