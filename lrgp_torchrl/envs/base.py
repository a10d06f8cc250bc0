"""The goal-environment contract (docs/design.md, "Contracts"; thesis Section 2.3).

Every goal env of this package is a batched TorchRL :class:`~torchrl.envs.EnvBase` whose
tensordicts carry ``observation`` (the state), ``achieved_goal`` (sgm of the state) and
``desired_goal`` at the root after reset and under ``next`` after a step, with ``reward``,
``done``, ``terminated`` and ``truncated``. It exposes :meth:`GoalEnv.goal_achieved` (vectorised),
its goal space as a spec (:attr:`GoalEnv.goal_spec`, the high agent's action space) and as a
:class:`~lrgp_torchrl.envs.goal_space.Space` (:attr:`GoalEnv.goal_space`).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .goal_space import Space

__all__ = ["GoalEnv"]


class GoalEnv(EnvBase):
    """Base class of batched goal environments.

    Subclasses set :attr:`state_space`, :attr:`goal_space` and :attr:`max_episode_steps`, call
    :meth:`_make_goal_specs`, and implement ``_reset``/``_step``. Randomness comes only from
    :attr:`rng` (a :class:`torch.Generator`), so the same seed gives the same episodes.
    """

    state_space: Space
    goal_space: Space
    max_episode_steps: int
    #: index of the action that moves the agent (grid envs), read by the "forward" run-length rule
    forward_action: int | None = None
    #: names of the tensors that hold the envs' current state (saved by :meth:`env_state`)
    _state_keys: tuple[str, ...] = ()
    #: whether :meth:`env_state` / :meth:`load_env_state` restore the episodes in progress (our
    #: envs: their state tensors and RNG). A wrapped third-party env cannot (a gymnasium env's
    #: internals are not serialisable in general): a run resumed on it starts fresh episodes.
    restores_episodes: bool = True

    def __init__(self, *, batch_size=(), seed: int | None = None, device="cpu"):
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        self.rng = torch.Generator(device=self.device)
        self._set_seed(seed)

    # --- contract ------------------------------------------------------------------------------
    def goal_achieved(self, achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        """Whether each achieved goal achieves its desired goal (``[..., goal_dim]`` -> ``[...]``)."""
        return self.goal_space.same(achieved_goal, desired_goal)

    @property
    def goal_spec(self) -> Bounded:
        """The goal space as an unbatched spec (the high agent's action space)."""
        return self.observation_spec["desired_goal"][(0,) * self.batch_dims] if self.batch_dims else self.observation_spec["desired_goal"]

    def _make_goal_specs(self, obs_low, obs_high, action_spec):
        bs = self.batch_size
        obs_low = torch.as_tensor(obs_low, dtype=torch.float32)
        obs_high = torch.as_tensor(obs_high, dtype=torch.float32)
        g = self.goal_space

        def box(low, high):
            return Bounded(low=low.expand(*bs, low.numel()).clone(), high=high.expand(*bs, high.numel()).clone(),
                           shape=(*bs, low.numel()), dtype=torch.float32, device=self.device)

        self.observation_spec = Composite(
            observation=box(obs_low, obs_high),
            achieved_goal=box(g.low, g.high),
            desired_goal=box(g.low, g.high),
            shape=bs,
            device=self.device,
        )
        self.action_spec = action_spec
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=self.device)
        self.full_done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(),
                                        shape=bs, device=self.device)

    def step_next(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The ``"next"`` tensordict of :meth:`step` (observation, goals, reward, done flags).

        For hot loops (the hierarchical collector steps once per tick): a goal env's ``_step``
        already writes every key and flag that ``EnvBase.step`` would add, so this calls it directly
        and skips ``step``'s per-call bookkeeping (about a third of a step at batch 1). The result
        equals ``step(tensordict)["next"]`` (tests/test_envs.py)."""
        if "action" not in tensordict.keys():
            raise KeyError(f"{type(self).__name__}.step_next needs an 'action' entry, got keys {list(tensordict.keys())}")
        return self._step(tensordict)

    def _reset_mask(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        """Which envs to reset: the ``_reset`` entry if there is one, else all of them."""
        if tensordict is not None and "_reset" in tensordict.keys():
            return tensordict.get("_reset").reshape(self.batch_size).to(self.device)
        return torch.ones(self.batch_size, dtype=torch.bool, device=self.device)

    def env_state(self) -> dict:
        """The envs' current state and RNG (for checkpoints that resume mid-episode)."""
        return {"rng": self.rng.get_state(), **{k: getattr(self, k).clone() for k in self._state_keys}}

    def load_env_state(self, state: dict) -> None:
        self.rng.set_state(state["rng"])
        for k in self._state_keys:
            setattr(self, k, state[k].clone().to(self.device))

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.rng.manual_seed(int(seed))

    def _check_action_shape(self, action: torch.Tensor, event_shape: tuple[int, ...]):
        expected = (*self.batch_size, *event_shape)
        if tuple(action.shape) != expected:
            raise ValueError(
                f"{type(self).__name__}: action has shape {tuple(action.shape)}, expected {expected} "
                f"(batch_size {tuple(self.batch_size)})"
            )
