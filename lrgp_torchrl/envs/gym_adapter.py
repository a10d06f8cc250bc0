"""Third-party gymnasium goal envs as :class:`~lrgp_torchrl.envs.base.GoalEnv` (docs/design.md,
"Contracts"; thesis Section 2.3, goal-conditioned UMDPs).

:class:`GymGoalEnv` is a thin batched EnvBase over a gymnasium env whose observations are a
``Dict`` with ``observation``, ``achieved_goal`` and ``desired_goal`` (the gymnasium-robotics
convention: PointMaze, AntMaze, Fetch, Hand). Batch size ``()`` wraps one ``gymnasium.Env``;
batch size ``[B]`` wraps a ``gymnasium.vector.SyncVectorEnv`` of B envs with autoreset disabled,
so that a partial reset (``_reset`` mask) resets exactly the masked envs (gymnasium's
``reset(options={"reset_mask": ...})``).

A finished episode is absorbing until it is reset: stepping a batch in which some envs are done
(as batched evaluation loops and the hierarchical collector do, masking those rows out) returns
their last transition again, unchanged. Gymnasium's vector env refuses to step an env whose
episode it ended (autoreset disabled), so such envs are restarted out of sight before the batch is
stepped and their new episode is never shown; the next ``_reset`` of those rows starts a fresh one.

Goal achievement (:meth:`GymGoalEnv.goal_achieved`, vectorised), first that applies:

1. ``tolerance=eps`` given: ``||achieved - desired||_2 <= eps``;
2. the env has a ``distance_threshold`` (Fetch, Hand): the same test with it;
3. the env has ``compute_terminated(achieved, desired, info)`` (PointMaze with
   ``continuing_task=False``): that function, called on the whole batch, or row by row when it
   only takes single goals.

This order differs from "compute_terminated first" on purpose: Fetch's ``compute_terminated`` is
always False, and PointMaze's is always False when ``continuing_task=True`` (its default), which
we refuse with a clear error. The reward is recomputed sparse, -1 per step and 0 on the step
whose next achieved goal achieves the desired goal; ``terminated`` is that achievement or the
env's own termination; ``truncated`` is the env's truncation or our step counter reaching
``max_episode_steps``.

:attr:`GymGoalEnv.goal_space` is a continuous :class:`Space` over the ``desired_goal`` box (or
``goal_low``/``goal_high``, needed where the box is unbounded and the goal space is to be an
action space) with per-dimension tolerance ``goal_tolerance`` (default: the Euclidean tolerance),
read by reachability and visited-goal look-ups.
"""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from .base import GoalEnv
from .goal_space import Space

__all__ = ["GymGoalEnv", "make_gym_goal_env"]

_GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class GymGoalEnv(GoalEnv):
    """A gymnasium goal env (``Dict`` observations) as a batched goal env.

    Args:
        env: a ``gymnasium.Env`` (batch size ``()``) or a ``gymnasium.vector.VectorEnv`` with
            ``autoreset_mode=AutoresetMode.DISABLED`` (batch size ``[num_envs]``).
        tolerance: Euclidean goal tolerance of :meth:`goal_achieved` (see the module docstring for
            what is used without it).
        goal_tolerance: per-dimension tolerance of :attr:`goal_space` (default ``tolerance`` or
            the env's ``distance_threshold``).
        max_episode_steps: time limit (a truncation); default the env spec's.
        goal_low, goal_high: bounds of the goal space (default the ``desired_goal`` box).
        seed: seeds :attr:`rng` and the gymnasium env's first reset.
        device: where the tensordicts live.
    """

    # the wrapped gymnasium env's state (e.g. MuJoCo's) is not saved: a resumed run restarts episodes
    restores_episodes = False

    def __init__(self, env, *, tolerance: float | None = None, goal_tolerance=None,
                 max_episode_steps: int | None = None, goal_low=None, goal_high=None,
                 seed: int | None = None, device="cpu"):
        if isinstance(env, VectorEnv):
            mode = env.metadata.get("autoreset_mode", getattr(env, "autoreset_mode", None))
            if mode != AutoresetMode.DISABLED:
                raise ValueError(f"GymGoalEnv needs a vector env with autoreset_mode=AutoresetMode.DISABLED "
                                 f"(partial resets come from TorchRL), got {mode}")
            batch_size = (env.num_envs,)
            obs_space, act_space = env.single_observation_space, env.single_action_space
            sub_envs = getattr(env, "envs", None)
            inner = sub_envs[0] if sub_envs else None
        elif isinstance(env, gymnasium.Env):
            batch_size = ()
            obs_space, act_space, inner = env.observation_space, env.action_space, env
        else:
            raise TypeError(f"GymGoalEnv wraps a gymnasium.Env or gymnasium.vector.VectorEnv, got {type(env).__name__}")
        if not isinstance(obs_space, spaces.Dict) or any(k not in obs_space.spaces for k in _GOAL_KEYS):
            raise ValueError(f"GymGoalEnv needs a Dict observation space with keys {list(_GOAL_KEYS)}, got {obs_space}")
        for k in _GOAL_KEYS:
            if not isinstance(obs_space[k], spaces.Box):
                raise ValueError(f"observation space {k!r} must be a Box, got {obs_space[k]}")
        if obs_space["achieved_goal"].shape != obs_space["desired_goal"].shape or len(obs_space["desired_goal"].shape) != 1:
            raise ValueError(f"achieved_goal and desired_goal must be flat boxes of one shape, got "
                             f"{obs_space['achieved_goal'].shape} and {obs_space['desired_goal'].shape}")
        super().__init__(batch_size=batch_size, seed=seed, device=device)
        self.env = env
        unwrapped = inner.unwrapped if inner is not None else None

        # goal achievement (see the module docstring)
        if tolerance is None and unwrapped is not None and getattr(unwrapped, "distance_threshold", None) is not None:
            tolerance = float(unwrapped.distance_threshold)
        if tolerance is not None:
            if not (isinstance(tolerance, (int, float)) and tolerance > 0):
                raise ValueError(f"tolerance must be a positive number, got {tolerance!r}")
            self.tolerance, self._compute_terminated = float(tolerance), None
        else:
            fn = getattr(unwrapped, "compute_terminated", None) if unwrapped is not None else None
            if fn is None:
                raise ValueError("GymGoalEnv: the env has neither distance_threshold nor compute_terminated; "
                                 "pass tolerance= (Euclidean goal tolerance)")
            if getattr(unwrapped, "continuing_task", False):
                raise ValueError("GymGoalEnv: the env is a continuing task (compute_terminated is always False); "
                                 "create it with continuing_task=False or pass tolerance=")
            self.tolerance, self._compute_terminated = None, fn
        if goal_tolerance is None:
            if self.tolerance is None:
                raise ValueError("GymGoalEnv: goal achievement comes from compute_terminated; pass goal_tolerance= "
                                 "(per-dimension tolerance of goal_space, used by reachability look-ups)")
            goal_tolerance = self.tolerance

        # time limit
        if max_episode_steps is None:
            spec = getattr(inner, "spec", None)
            max_episode_steps = getattr(spec, "max_episode_steps", None)
        if not isinstance(max_episode_steps, int) or isinstance(max_episode_steps, bool) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive integer (the env spec has none), got {max_episode_steps!r}")
        self.max_episode_steps = max_episode_steps

        # spaces and specs
        g_box = obs_space["desired_goal"]
        g_low = torch.as_tensor(g_box.low if goal_low is None else goal_low, dtype=torch.float32).flatten()
        g_high = torch.as_tensor(g_box.high if goal_high is None else goal_high, dtype=torch.float32).flatten()
        if g_low.shape != g_box.shape or g_high.shape != g_box.shape:
            raise ValueError(f"goal_low/goal_high must have shape {g_box.shape}, got {tuple(g_low.shape)}, {tuple(g_high.shape)}")
        self.goal_space = Space(low=g_low, high=g_high, discrete=False, tolerance=goal_tolerance).to(self.device)
        o_box = obs_space["observation"]
        if len(o_box.shape) != 1:
            raise ValueError(f"observation must be a flat box, got shape {o_box.shape}")
        self.state_space = Space(low=o_box.low, high=o_box.high, discrete=False, tolerance=goal_tolerance)
        bs = self.batch_size
        self._act_space = act_space
        if isinstance(act_space, spaces.Box):
            action_spec = self._box_spec(act_space.low, act_space.high)
        elif isinstance(act_space, spaces.Discrete):
            if act_space.start != 0:
                raise ValueError(f"Discrete action spaces must start at 0, got start={act_space.start}")
            action_spec = Categorical(int(act_space.n), shape=bs, dtype=torch.int64, device=self.device)
        else:
            raise ValueError(f"GymGoalEnv supports Box and Discrete action spaces, got {act_space}")
        self.observation_spec = Composite(
            observation=self._box_spec(o_box.low, o_box.high),
            achieved_goal=self._box_spec(obs_space["achieved_goal"].low, obs_space["achieved_goal"].high),
            desired_goal=self._box_spec(g_low, g_high),
            shape=bs, device=self.device)
        self.action_spec = action_spec
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=self.device)
        self.full_done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(),
                                        shape=bs, device=self.device)
        self._steps = torch.zeros(bs, dtype=torch.long, device=self.device)
        self._obs: TensorDictBase | None = None
        self._last: TensorDictBase | None = None  # the last step's output, repeated by finished envs
        self._finished = torch.zeros(bs, dtype=torch.bool)  # done and not reset since
        self._gym_ended = np.zeros(bs, dtype=bool)  # ended by gymnasium itself (it will not step them)

    def _box_spec(self, low, high):
        low = torch.as_tensor(np.asarray(low), dtype=torch.float32).flatten()
        high = torch.as_tensor(np.asarray(high), dtype=torch.float32).flatten()
        shape = (*self.batch_size, low.numel())
        if torch.isfinite(low).all() and torch.isfinite(high).all():
            return Bounded(low=low.expand(shape).clone(), high=high.expand(shape).clone(), shape=shape,
                           dtype=torch.float32, device=self.device)
        return Unbounded(shape=shape, dtype=torch.float32, device=self.device)

    # --- contract ------------------------------------------------------------------------------
    def goal_achieved(self, achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        """Whether each achieved goal achieves its desired goal (``[..., goal_dim]`` -> ``[...]``)."""
        dim = self.goal_space.dim
        if achieved_goal.shape[-1] != dim or desired_goal.shape[-1] != dim:
            raise ValueError(f"expected goals of dimension {dim}, got {achieved_goal.shape[-1]} and {desired_goal.shape[-1]}")
        if self._compute_terminated is None:
            return torch.linalg.vector_norm(achieved_goal - desired_goal, dim=-1) <= self.tolerance
        a, d = torch.broadcast_tensors(achieved_goal, desired_goal)
        shape = a.shape[:-1]
        a_np = a.detach().reshape(-1, dim).cpu().numpy()
        d_np = d.detach().reshape(-1, dim).cpu().numpy()
        out = np.asarray(self._compute_terminated(a_np, d_np, {}))
        if out.shape != (a_np.shape[0],):  # a scalar API: one goal at a time
            out = np.array([bool(self._compute_terminated(x, y, {})) for x, y in zip(a_np, d_np)])
        return torch.as_tensor(out.astype(bool), device=achieved_goal.device).reshape(shape)

    # --- seeding ---------------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2 ** 31 - 1, ()).item())
        super()._set_seed(seed)
        self._reset_seed = int(seed)  # given to the gymnasium env on its next reset

    # --- gymnasium I/O ---------------------------------------------------------------------------
    def _to_td(self, obs: dict[str, Any]) -> TensorDictBase:
        # torch.tensor copies (torch.as_tensor would share a float32 array's memory): a gymnasium env
        # may hand out the same arrays every step, written in place, while the collector and HER
        # keep a step's tensors until its episode ends (as EnvBase.rollout keeps its steps)
        return TensorDict({k: torch.tensor(np.asarray(obs[k]), dtype=torch.float32).reshape(*self.batch_size, -1)
                           for k in _GOAL_KEYS}, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        seed, self._reset_seed = self._reset_seed, None
        if self._obs is None or mask.all():
            obs, _ = self.env.reset(seed=seed)
        elif mask.any():
            if self.batch_dims:
                obs, _ = self.env.reset(seed=seed, options={"reset_mask": mask.cpu().numpy().astype(bool)})
            else:
                obs, _ = self.env.reset(seed=seed)
        else:
            obs = None
        if obs is not None:
            self._obs = self._to_td(obs)
        self._steps = torch.where(mask, torch.zeros_like(self._steps), self._steps)
        m = mask.cpu()
        self._finished = self._finished & ~m
        self._gym_ended = self._gym_ended & ~m.numpy()
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        return self._obs.clone().update(dict(done=false, terminated=false.clone(), truncated=false.clone()))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if isinstance(self._act_space, spaces.Discrete):
            self._check_action_shape(action, ())
            if action.is_floating_point():
                raise TypeError(f"GymGoalEnv: actions are integers 0..{self._act_space.n - 1}, got dtype {action.dtype}")
            bad = (action < 0) | (action >= self._act_space.n)
            a = action.cpu().numpy().astype(np.int64)
        else:
            self._check_action_shape(action, self._act_space.shape)
            low = torch.as_tensor(self._act_space.low, dtype=torch.float32)
            high = torch.as_tensor(self._act_space.high, dtype=torch.float32)
            u = action.detach().float().cpu()
            bad = (~torch.isfinite(u) | (u < low) | (u > high)).flatten(self.batch_dims).any(-1)
            a = u.numpy().astype(self._act_space.dtype)
        if bad.any():
            raise ValueError(f"GymGoalEnv: action out of the action space {self._act_space}: {action[bad].tolist()}")
        finished = self._finished
        if finished.any():
            if not self.batch_dims or finished.all():
                return self._last.clone()
            if self._gym_ended.any():  # restarted out of sight, so that gymnasium steps the batch
                self.env.reset(options={"reset_mask": self._gym_ended.copy()})
        obs, _, env_terminated, env_truncated, _ = self.env.step(a)
        self._gym_ended = (np.asarray(env_terminated) | np.asarray(env_truncated)).reshape(self.batch_size)
        new_obs = self._to_td(obs)
        live = ~finished.to(self.device)
        self._steps = self._steps + live.long()
        shape = (*self.batch_size, 1)
        reached = self.goal_achieved(new_obs["achieved_goal"], new_obs["desired_goal"]).reshape(shape)
        terminated = reached | torch.as_tensor(np.asarray(env_terminated), device=self.device).reshape(shape)
        truncated = (torch.as_tensor(np.asarray(env_truncated), device=self.device).reshape(shape)
                     | (self._steps >= self.max_episode_steps).reshape(shape)) & ~terminated
        out = new_obs.update(dict(reward=reached.float() - 1.0, terminated=terminated, truncated=truncated,
                                  done=terminated | truncated))
        if finished.any():  # finished envs repeat their last transition
            out = torch.where(live.reshape(self.batch_size), out, self._last)
        self._last = out.clone()
        self._obs = self._last.select(*_GOAL_KEYS)  # the same tensors: neither is written in place
        self._finished = finished | out["done"].reshape(self.batch_size).cpu()
        return out

    def render(self, index=None, **kwargs):
        """The gymnasium env's ``render()`` (env ``index`` of a vector env, default 0)."""
        if self.batch_dims:
            return self.env.envs[0 if index is None else int(index)].render(**kwargs)
        return self.env.render(**kwargs)

    def close(self, *, raise_if_closed: bool = True):
        try:
            self.env.close()
        finally:
            super().close(raise_if_closed=raise_if_closed)


def make_gym_goal_env(env_id: str, *, batch_size=(), seed: int | None = None, device="cpu",
                      tolerance: float | None = None, goal_tolerance=None, max_episode_steps: int | None = None,
                      goal_low=None, goal_high=None, **make_kwargs) -> GymGoalEnv:
    """Build a registered gymnasium goal env as a :class:`GymGoalEnv`: ``gymnasium.make(env_id,
    **make_kwargs)`` for ``batch_size=()``, a ``SyncVectorEnv`` of B of them (autoreset disabled)
    for ``batch_size=[B]``. E.g. ``make_gym_goal_env("PointMaze_UMaze-v3", continuing_task=False,
    goal_tolerance=0.45, batch_size=[8])`` (:func:`lrgp_torchrl.envs.make_pointmaze` adds goal
    bounds; ``make_env("pointmaze")``; with gymnasium-robotics)."""
    batch_size = tuple(torch.Size(batch_size))
    if len(batch_size) > 1 or (batch_size and batch_size[0] < 1):
        raise ValueError(f"batch_size must be () or [B] with B >= 1, got {batch_size}")
    if env_id not in gymnasium.registry:
        raise ValueError(f"unknown gymnasium env id {env_id!r} (is the package that registers it imported?)")
    if max_episode_steps is not None:
        make_kwargs["max_episode_steps"] = max_episode_steps

    def make_one():
        return gymnasium.make(env_id, **make_kwargs)

    if batch_size:
        env = gymnasium.vector.SyncVectorEnv([make_one] * batch_size[0], autoreset_mode=AutoresetMode.DISABLED)
    else:
        env = make_one()
    return GymGoalEnv(env, tolerance=tolerance, goal_tolerance=goal_tolerance, max_episode_steps=max_episode_steps,
                      goal_low=goal_low, goal_high=goal_high, seed=seed, device=device)
