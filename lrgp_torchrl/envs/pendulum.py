"""Goal Pendulum (thesis Section 5.1.2, Table A.5) as a torch-native batched EnvBase.

Dynamics are gymnasium's ``Pendulum-v1`` exactly (``max_speed`` 8, ``max_torque`` 2, ``dt`` 0.05,
``g`` 10, ``m`` 1, ``l`` 1)::

    u      = clip(u, -2, 2)
    thdot' = clip(thdot + (3 g / (2 l) sin(th) + 3 / (m l^2) u) dt, -8, 8)
    th'    = th + thdot' dt

The internal state is ``(th, thdot)`` with ``th = 0`` up, increasing counter-clockwise; we keep
``th`` normalised to ``[-pi, pi)`` after each step (gymnasium lets it grow; the observation is the
same). The observation is ``(cos th, sin th, thdot)`` and the state-goal mapping is thesis eq. 5.1,
``sgm(s) = (atan2(sin th, cos th), thdot)``. The episode goal is always ``(0, 0)`` (free end up,
at rest); it is achieved when ``|normalize(th_s - th_g)| < 0.15`` and ``|thdot_s - thdot_g| < 1``
(thesis eq. 5.2 with the tolerances of Table A.5), which the inherited
:meth:`~lrgp_torchrl.envs.base.GoalEnv.goal_achieved` implements through :attr:`goal_space`.
Reward is sparse: -1 per step, 0 on the step that achieves the goal, which terminates the episode;
it is computed from the float32 ``achieved_goal`` the step writes, so recomputing it from stored
data (HER) gives the same answer.

Thesis modification of the start: "a random position close to its stable point (free extreme
facing down) with zero velocity": ``th = normalize(pi + U(-start_noise, start_noise))`` and
``thdot = 0``. The thesis gives no number; ``start_noise = 0.2`` rad is our choice (close to the
bottom, and far from the goal's 0.15 rad tolerance band, so no episode starts achieved).

Episode length: ``max_steps = 200``, Pendulum-v1's own time limit, reached as a truncation. The
thesis states no limit for Pendulum; with ``Hl = 15`` and ``Hh = 15`` (Table A.5) an LRGP episode
has at most ``15 * 15 = 225`` low-level steps on its own, so 200 binds only on the longest LRGP
episodes, while it keeps the flat baselines (SAC, SAC + HER) on the standard horizon and gives
every method the same step budget per episode.

Actions are torques of shape ``(*batch, 1)`` in ``[-2, 2]``; a torque outside that range or not
finite raises ``ValueError`` (gymnasium would clip silently, which hides policy bugs).

State space (:attr:`state_space`, over the observation ``(cos, sin, thdot)``): continuous, with
tolerances ``(0.15, 0.15, 1.0)``: a chord of 0.15 in ``cos``/``sin`` is about the goal's 0.15 rad
angle tolerance, and 1.0 rad/s is its velocity tolerance.
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded

from .base import GoalEnv
from .goal_space import Space, normalize_angle

__all__ = ["GoalPendulumEnv"]


class GoalPendulumEnv(GoalEnv):
    """Batched goal Pendulum (thesis Section 5.1.2).

    Args:
        max_steps: time limit (a truncation); default 200, Pendulum-v1's.
        start_noise: half-width (rad) of the uniform start noise around the bottom (``th = pi``).
        angle_tolerance, velocity_tolerance: the goal tolerances of eq. 5.2 (Table A.5: 0.15 rad,
            1 rad/s).
        batch_size, seed, device: as for any EnvBase; ``seed`` seeds :attr:`rng`.
        dtype: precision of the internal state and dynamics (``torch.float32`` or
            ``torch.float64``); observations and goals are float32 either way.
    """

    _state_keys = ("_theta", "_theta_dot", "_goal", "_steps")

    max_speed = 8.0
    max_torque = 2.0
    dt = 0.05
    g = 10.0
    m = 1.0
    l = 1.0  # noqa: E741 (the pendulum's length, gymnasium's name)

    def __init__(self, max_steps: int = 200, start_noise: float = 0.2, angle_tolerance: float = 0.15,
                 velocity_tolerance: float = 1.0, *, batch_size=(), seed: int | None = None, device="cpu",
                 dtype: torch.dtype = torch.float32):
        if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        if not (isinstance(start_noise, (int, float)) and 0 <= start_noise <= math.pi):
            raise ValueError(f"start_noise must be a number in [0, pi], got {start_noise!r}")
        for name, tol in (("angle_tolerance", angle_tolerance), ("velocity_tolerance", velocity_tolerance)):
            if not (isinstance(tol, (int, float)) and tol > 0):
                raise ValueError(f"{name} must be a positive number, got {tol!r}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
        super().__init__(batch_size=batch_size, seed=seed, device=device)
        self.max_episode_steps = max_steps
        self.start_noise = float(start_noise)
        self.dtype = dtype
        ms = self.max_speed
        self.state_space = Space(low=[-1, -1, -ms], high=[1, 1, ms], discrete=False,
                                 tolerance=[angle_tolerance, angle_tolerance, velocity_tolerance])
        self.goal_space = Space(low=[-math.pi, -ms], high=[math.pi, ms], discrete=False,
                                tolerance=[angle_tolerance, velocity_tolerance], angle_dims=(0,)).to(self.device)
        bs = self.batch_size
        action_spec = Bounded(low=-self.max_torque, high=self.max_torque, shape=(*bs, 1), dtype=torch.float32,
                              device=self.device)
        self._make_goal_specs([-1, -1, -ms], [1, 1, ms], action_spec)
        self._theta = torch.full(bs, math.pi, dtype=dtype, device=self.device)
        self._theta_dot = torch.zeros(bs, dtype=dtype, device=self.device)
        self._goal = torch.zeros(*bs, 2, dtype=torch.float32, device=self.device)
        self._steps = torch.zeros(bs, dtype=torch.long, device=self.device)

    # --- state -----------------------------------------------------------------------------------
    @property
    def state(self) -> torch.Tensor:
        """The internal state ``(theta, theta_dot)`` as ``[*batch, 2]`` in :attr:`dtype`."""
        return torch.stack([self._theta, self._theta_dot], -1)

    def set_state(self, theta, theta_dot) -> TensorDictBase:
        """Set the internal state exactly (tests, demos); values broadcast to the batch size.

        ``theta`` is normalised to ``[-pi, pi)``; ``|theta_dot|`` must not exceed 8. Returns the
        observation tensordict of the new state (like :meth:`reset`, step counters unchanged).
        """
        kw = dict(dtype=self.dtype, device=self.device)
        try:
            theta = torch.as_tensor(theta, **kw).expand(self.batch_size).clone()
            theta_dot = torch.as_tensor(theta_dot, **kw).expand(self.batch_size).clone()
        except RuntimeError as e:
            raise ValueError(f"GoalPendulumEnv.set_state: theta and theta_dot must broadcast to the batch size "
                             f"{tuple(self.batch_size)}: {e}") from None
        if not (torch.isfinite(theta).all() and torch.isfinite(theta_dot).all()):
            raise ValueError("GoalPendulumEnv.set_state: theta and theta_dot must be finite")
        if (theta_dot.abs() > self.max_speed).any():
            raise ValueError(f"GoalPendulumEnv.set_state: |theta_dot| must be <= {self.max_speed}, "
                             f"got {theta_dot.abs().max().item()}")
        self._theta, self._theta_dot = normalize_angle(theta), theta_dot
        return self._with_flags(self._observe())

    # --- observation -----------------------------------------------------------------------------
    def _observe(self) -> TensorDictBase:
        cos, sin = torch.cos(self._theta), torch.sin(self._theta)
        observation = torch.stack([cos, sin, self._theta_dot], -1).float()
        achieved_goal = torch.stack([torch.atan2(sin, cos), self._theta_dot], -1).float()  # sgm, eq. 5.1
        return TensorDict(observation=observation, achieved_goal=achieved_goal, desired_goal=self._goal.clone(),
                          batch_size=self.batch_size, device=self.device)

    def _with_flags(self, td: TensorDictBase) -> TensorDictBase:
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        return td.update(dict(done=false, terminated=false.clone(), truncated=false.clone()))

    # --- dynamics --------------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        noise = torch.rand(self.batch_size, generator=self.rng, dtype=self.dtype, device=self.device)
        theta = normalize_angle(math.pi + (2 * noise - 1) * self.start_noise)
        self._theta = torch.where(mask, theta, self._theta)
        self._theta_dot = torch.where(mask, torch.zeros_like(self._theta_dot), self._theta_dot)
        self._steps = torch.where(mask, torch.zeros_like(self._steps), self._steps)
        return self._with_flags(self._observe())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        self._check_action_shape(action, (1,))
        if action.is_complex() or action.dtype == torch.bool:
            raise ValueError(f"GoalPendulumEnv: actions are real torques, got dtype {action.dtype}")
        u = action.to(device=self.device, dtype=self.dtype)[..., 0]
        if not bool((u.abs() <= self.max_torque).all()):  # NaN fails the comparison too
            bad = ~(u.abs() <= self.max_torque)
            raise ValueError(f"GoalPendulumEnv: torques must be finite and within [-{self.max_torque}, "
                             f"{self.max_torque}], got {u[bad].tolist()}")
        g, m, l, dt = self.g, self.m, self.l, self.dt
        theta_dot = self._theta_dot + (3 * g / (2 * l) * torch.sin(self._theta) + 3.0 / (m * l ** 2) * u) * dt
        theta_dot = theta_dot.clamp(-self.max_speed, self.max_speed)
        self._theta = normalize_angle(self._theta + theta_dot * dt)
        self._theta_dot = theta_dot
        self._steps = self._steps + 1
        td = self._observe()
        reached = self.goal_achieved(td["achieved_goal"], td["desired_goal"]).unsqueeze(-1)
        truncated = (self._steps >= self.max_episode_steps).unsqueeze(-1) & ~reached
        return td.update(dict(reward=reached.float() - 1.0, terminated=reached, truncated=truncated,
                              done=reached | truncated))

    # --- views -----------------------------------------------------------------------------------
    def render(self, index=None, goal_stack=None, **kwargs):
        """RGB array of env ``index`` (thesis Figure 5.3); see :mod:`lrgp_torchrl.envs.render`."""
        from .render import render_pendulum

        return render_pendulum(self, index=index, goal_stack=goal_stack, **kwargs)
