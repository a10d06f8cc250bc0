"""Goal-conditioned agents: TensorDict actors with stock TorchRL losses (thesis Sections 4.3.1,
4.3.2 and 5.2; Appendix A, Tables A.1, A.2 and A.4).

LRGP's two hierarchies are each an off-policy learner over a UMDP (thesis Section 2.3): the low
agent acts in the environment's action space (DDQN for Simple MiniGrid, Table A.1), the high agent
proposes goals, its action space being the goal space (SAC by default, Table A.2; DDPG, TD3 and
DDQN over grid cells are compared in Section 5.2). Every network is a UVFA "concatenate" MLP
(:class:`~lrgp_torchrl.modules.networks.GoalConditionedMLP`) reading ``observation`` and
``desired_goal``; targets read them from ``next`` (the goal does not change in a transition).

An :class:`Agent` bundles the exploration policy, the deterministic policy, a stock TorchRL loss
(``DQNLoss(double_dqn=True)``, ``SACLoss``, ``TD3Loss``, ``DDPGLoss``), an AdamW optimiser
(lr 3e-4 for all networks) and a ``SoftUpdate`` (tau 0.005 after every update). Build one with
:func:`make_agent`.

Lean updates: by default the optimiser is the fused AdamW kernel (stepped through
:class:`~lrgp_torchrl.modules.optim.FusedAdamWStep`: the same kernel and state without
``Optimizer.step``'s per-call Python), the soft update is one
``foreach`` lerp over all target parameters (the same arithmetic as ``SoftUpdate.step``), and DDQN
and SAC compute their losses through :mod:`lrgp_torchrl.modules.fused`: the same losses and
gradients as the stock ``DQNLoss``/``SACLoss`` (tested), from the same parameter tensors, with
fewer and larger ops; their ``act`` goes through the same fused networks (same random draws as the
stock policy modules). ``update_path="lean"`` runs the stock loss modules and policies. The finiteness
check of the loss reads the value back on the host every ``check_every`` updates only (every
update on CPU, where a read costs nothing) and still names the update that failed.
``compile=True`` hands the fused arithmetic to ``torch.compile`` (inductor fuses its elementwise
ops around the matrix products; the first update of a machine builds the kernels, later runs load
them from inductor's cache; build times and gains: docs/speed.md, "Compiled fused updates"); with ``update_path="lean"`` it compiles the stock
loss forward and backward instead (slower than the fused arithmetic for SAC on this project's CPU).
``benchmarks/update_speed.py`` measures each setting (numbers in ``docs/speed.md``). Compiled fused
agents of the same network shapes share one graph (the parameters are its inputs); compiled stock
losses share one code object. Each new shape or setting adds a graph, and past dynamo's recompile
limit (8 per code object; TD3 needs two per agent) the extra ones silently run eagerly.
"""
from __future__ import annotations

import logging
from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, OneHot, TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import (Actor, AdditiveGaussianModule, EGreedyModule, ProbabilisticActor, QValueActor,
                             TanhNormal, ValueOperator)
from torchrl.objectives import DDPGLoss, DQNLoss, SACLoss, SoftUpdate, TD3Loss

from ..choices import AGENT_ALGORITHMS as ALGORITHMS
from ..choices import CONTINUOUS_ACTION_AGENTS as CONTINUOUS_ALGORITHMS
from ..choices import DISCRETE_ACTION_AGENTS as DISCRETE_ALGORITHMS
from ..choices import UPDATE_PATHS
from .fused import _CompiledOrEager, fused_update_or_reason, resolve_compile
from .networks import GoalConditionedMLP, ScaledTanh, bounds_of
from .optim import FusedAdamWStep

__all__ = ["Agent", "make_agent", "ALGORITHMS", "DISCRETE_ALGORITHMS", "CONTINUOUS_ALGORITHMS"]


OBS_KEYS = ["observation", "desired_goal"]


class Agent(nn.Module):
    """One goal-conditioned learner (a hierarchy of LRGP, or a flat baseline).

    Attributes:
        name: the agent's name in messages (``"high"``, ``"low"``, ...).
        algorithm: ``"ddqn"``, ``"sac"``, ``"td3"`` or ``"ddpg"``.
        policy: exploration policy (TensorDict module reading ``observation`` and
            ``desired_goal``, writing ``action``).
        greedy: the deterministic policy (same networks).
        loss_module: the stock TorchRL loss.
        optimizer: AdamW over the loss module's parameters.
        target_updater: the ``SoftUpdate`` of the loss module's target networks.
        update_count: gradient steps taken.

    Use :func:`make_agent` to build one.
    """

    def __init__(self, *, name: str, algorithm: str, policy: TensorDictModule, greedy: TensorDictModule,
                 loss_module, optimizer: torch.optim.Optimizer, target_updater: SoftUpdate,
                 action_spec: TensorSpec, egreedy: EGreedyModule | None = None, update_path: str = "lean",
                 compile: bool | dict | None = False, check_every: int | None = None, policy_delay: int = 1):
        super().__init__()
        self.name, self.algorithm = name, algorithm
        self.policy, self.greedy, self.loss_module = policy, greedy, loss_module
        self.optimizer, self.target_updater = optimizer, target_updater
        self.action_spec = action_spec
        self.egreedy = egreedy
        self.update_count = 0
        if not isinstance(policy_delay, int) or policy_delay < 1:
            raise ValueError(f"policy_delay must be a positive integer, got {policy_delay!r}")
        self.policy_delay = policy_delay
        device = next(loss_module.parameters()).device
        if check_every is None:
            check_every = 1 if device.type == "cpu" else 100
        if not isinstance(check_every, int) or check_every < 1:
            raise ValueError(f"check_every must be a positive integer, got {check_every!r}")
        self.check_every = check_every
        self._finite_log = torch.ones(check_every, dtype=torch.bool, device=device)
        self._pending = 0  # updates logged in _finite_log since the last check
        if not target_updater.initialized:
            target_updater.init_()
        if update_path not in UPDATE_PATHS:
            raise ValueError(f"{name}: update_path must be one of {UPDATE_PATHS}, got {update_path!r}")
        # the optimiser's step without Optimizer.step's per-call Python where it is the fused AdamW
        # ("fused" and "lean"; "stock" steps through the optimiser itself)
        self._opt_step = FusedAdamWStep(optimizer) if update_path != "stock" else None
        #: one foreach lerp for the soft update ("fused" and "lean"); SoftUpdate.step ("stock")
        self.foreach_target_update = update_path != "stock"
        self._foreach = self._foreach_lists() if self.foreach_target_update else None
        fused = update_path == "fused"
        # with compile, the fused arithmetic is what gets compiled (the stock loss if not fused);
        # None (auto): compile where a C++ compiler is present
        compile = resolve_compile(compile)
        self._fused = _fused_or_none(loss_module, compile, name) if fused else None
        # acting through the fused networks too: same networks, same random draws as the stock
        # policy modules, without their TensorDict and distribution machinery (per env step)
        self._fast_act = self._fused is not None and (algorithm == "sac" or isinstance(action_spec, Categorical))
        if self._fused is not None:
            self._loss_backward = self._fused
        elif compile:
            kwargs = compile if isinstance(compile, dict) else {}
            self._loss_backward = _CompiledOrEager(self._loss_backward_eager, **kwargs)
        else:
            self._loss_backward = self._loss_backward_eager
        self.compiled = bool(compile)

    @property
    def fused(self) -> bool:
        """Whether updates run the fused arithmetic of :mod:`lrgp_torchrl.modules.fused`."""
        return self._fused is not None

    @property
    def update_draws_random(self) -> bool:
        """Whether an update draws from torch's global generator: SAC's sampled actions and TD3's
        target-policy noise do; a DDQN or DDPG update is a function of its batch alone (so a
        learner may draw several updates' replay batches at once and get the same batches)."""
        return self.algorithm in ("sac", "td3")

    def _foreach_lists(self):
        """The (target, source) parameters ``SoftUpdate.step`` lerps, as flat lists for one
        ``torch._foreach_lerp_`` call (same arithmetic: ``target += tau * (source - target)``)."""
        updater = self.target_updater
        sources, targets = [], []
        for key, src in updater._sources.items(True, True):
            key = key if isinstance(key, tuple) else (key,)
            sources.append(src.data)
            targets.append(updater._targets.get(("target_" + key[0], *key[1:])).data)
        return targets, sources, 1.0 - updater.eps

    def _apply(self, fn, recurse=True):
        out = super()._apply(fn, recurse)
        self._finite_log = fn(self._finite_log)
        if self.foreach_target_update:
            self._foreach = self._foreach_lists()
        if getattr(self, "_fused", None) is not None:
            self._fused.refresh()
        return out

    # --- acting ----------------------------------------------------------------------------------
    @property
    def epsilon(self) -> float | None:
        return None if self.egreedy is None else float(self.egreedy.eps)

    def set_epsilon(self, eps: float) -> None:
        """Set the epsilon of epsilon-greedy exploration (a no-op for agents without one)."""
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0.0 <= eps <= 1.0:
            raise ValueError(f"{self.name}: epsilon must be a number in [0, 1], got {eps!r}")
        if self.egreedy is not None:
            self.egreedy.eps.fill_(float(eps))

    @torch.no_grad()
    def act(self, td: TensorDictBase, explore: bool = True) -> TensorDictBase:
        """Write ``action`` into ``td`` (batched or not) from its ``observation`` and
        ``desired_goal``: sampled / epsilon-greedy / noisy if ``explore``, else deterministic."""
        obs = td.get("observation", None)
        goal = td.get("desired_goal", None)
        if obs is None or goal is None:
            raise KeyError(f"{self.name}: act needs 'observation' and 'desired_goal' in the tensordict, got {list(td.keys())}")
        if obs.shape[:-1] != td.batch_size or goal.shape[:-1] != td.batch_size:
            raise ValueError(f"{self.name}: the tensordict's batch_size {tuple(td.batch_size)} must be the leading dims of "
                             f"observation {tuple(obs.shape)} and desired_goal {tuple(goal.shape)}")
        if self._fast_act:
            x = torch.cat([obs, goal], -1)
            if td.batch_dims == 1:  # [n, F] already (the collector's case): no reshapes, in or out
                return td.update(self._fused.act(x, explore, None if self.egreedy is None else self.egreedy.eps))
            out = self._fused.act(x.reshape(-1, x.shape[-1]), explore, None if self.egreedy is None else self.egreedy.eps)
            lead = tuple(td.batch_size)
            for key, value in out.items():
                td.set(key, value.reshape(lead + value.shape[1:]))
            return td
        with set_exploration_type(ExplorationType.RANDOM if explore else ExplorationType.DETERMINISTIC):
            return (self.policy if explore else self.greedy)(td)

    # --- learning --------------------------------------------------------------------------------
    def _loss_backward_eager(self, batch: TensorDictBase, with_actor: bool = True):
        losses = self.loss_module(batch)
        total = sum(v for k, v in losses.items() if k.startswith("loss") and (with_actor or k != "loss_actor"))
        total.backward()
        return losses.detach(), total.detach()

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One gradient step on ``batch``: the sum of the loss's ``loss*`` terms, backward, AdamW
        step, soft target update. Returns the detached loss tensordict.

        ``batch`` holds ``observation``, ``desired_goal``, ``action`` and ``next`` (``observation``,
        ``reward``, ``done``, ``terminated`` and ``desired_goal``; a missing ``next.desired_goal``
        is taken from the root: the goal does not change in a transition).

        Raises:
            RuntimeError: naming the agent and the update if a loss is not finite.
        """
        if batch.get(("next", "desired_goal"), None) is None:
            goal = batch.get("desired_goal", None)
            if goal is None:
                raise KeyError(f"{self.name}: the batch has no 'desired_goal'")
            batch.set(("next", "desired_goal"), goal)
        with_actor = self.policy_delay == 1 or (self.update_count + 1) % self.policy_delay == 0
        opt_step = self._opt_step
        if opt_step is not None and opt_step.optimizer is not self.optimizer:  # an optimiser set by hand
            opt_step = self._opt_step = FusedAdamWStep(self.optimizer)
        if opt_step is not None:
            opt_step.zero_grad()
        else:
            self.optimizer.zero_grad(set_to_none=True)
        losses, total = self._loss_backward(batch, with_actor)
        if self.check_every == 1:
            if not bool(torch.isfinite(total)):
                self._raise_non_finite(self.update_count + 1, losses)
        else:
            self._finite_log[self._pending] = torch.isfinite(total)
            self._pending += 1
        if opt_step is not None:
            opt_step.step()
        else:
            self.optimizer.step()
        if self._foreach is not None:
            torch._foreach_lerp_(*self._foreach)
        else:
            self.target_updater.step()
        self.update_count += 1
        if self._pending == self.check_every:
            self.check_finite()
        return losses

    def check_finite(self) -> None:
        """Raise if any update since the last check had a non-finite loss (called automatically
        every ``check_every`` updates)."""
        pending, self._pending = self._pending, 0
        if pending == 0:
            return
        log = self._finite_log[:pending]
        if not bool(log.all()):
            first = int((~log).nonzero()[0, 0])
            self._finite_log.fill_(True)
            self._raise_non_finite(self.update_count - pending + first + 1, None)

    def _raise_non_finite(self, update: int, losses):
        detail = ""
        if losses is not None:
            detail = ": " + ", ".join(f"{k}={float(v):.4g}" for k, v in losses.items() if k.startswith("loss"))
        raise RuntimeError(f"agent {self.name!r} ({self.algorithm}): non-finite loss at update {update} "
                           f"(update count {self.update_count}){detail}")

    # --- checkpoints -----------------------------------------------------------------------------
    def get_extra_state(self):
        return {"optimizer": self.optimizer.state_dict(), "update_count": self.update_count}

    def set_extra_state(self, state):
        self.optimizer.load_state_dict(state["optimizer"])
        self.update_count = int(state["update_count"])

    def extra_repr(self) -> str:
        return f"name={self.name!r}, algorithm={self.algorithm!r}, update_count={self.update_count}"


_logged_fallbacks: set = set()


def _fused_or_none(loss, compile, name: str):
    """The fused update of ``loss``, or None (the stock loss) where it does not apply, logged
    once per reason and process."""
    update = fused_update_or_reason(loss, compile=compile)
    if not isinstance(update, str):
        return update
    reason = update
    if reason not in _logged_fallbacks:
        _logged_fallbacks.add(reason)
        # TD3 and DDPG have no fused update by design (not a fallback): debug level; a DQN/SAC setting
        # the fused update does not handle is a fallback: a warning
        level = logging.WARNING if isinstance(loss, (DQNLoss, SACLoss)) else logging.DEBUG
        logging.getLogger("lrgp_torchrl").log(
            level, "agent %r: the fused update does not handle %s; running the stock %s", name, reason,
            type(loss).__name__)
    return None


# --- factory -----------------------------------------------------------------------------------
def _leaf(spec, key: str, what: str) -> TensorSpec:
    if isinstance(spec, Composite):
        if key not in spec.keys():
            raise ValueError(f"{what}: a Composite spec must hold {key!r}, got keys {list(spec.keys())}")
        spec = spec[key]
    if not isinstance(spec, TensorSpec):
        raise TypeError(f"{what} must be a TensorSpec, got {type(spec).__name__}")
    return spec


def _vector_bounds(spec: TensorSpec, what: str):
    if len(spec.shape) != 1:
        raise ValueError(f"{what} must be an unbatched vector spec of shape (n,), got shape {tuple(spec.shape)}")
    return bounds_of(spec)


def _check_action_space(algorithm: str, action_spec: TensorSpec):
    if algorithm in DISCRETE_ALGORITHMS:
        ok = isinstance(action_spec, (Categorical, OneHot)) and (
            len(action_spec.shape) == 0 if isinstance(action_spec, Categorical) else len(action_spec.shape) == 1)
        need = "a Categorical (shape ()) or OneHot (shape (n,)) action spec"
    else:
        ok = (isinstance(action_spec, Bounded) and action_spec.dtype.is_floating_point
              and len(action_spec.shape) == 1)
        if ok:
            low, high = bounds_of(action_spec)
            ok = bool(torch.isfinite(low).all() and torch.isfinite(high).all() and (high > low).all())
        need = "a continuous Bounded action spec of shape (n,) with finite low < high"
    if not ok:
        raise ValueError(f"algorithm {algorithm!r} cannot act in action space {type(action_spec).__name__}"
                         f"(shape={tuple(action_spec.shape)}, dtype={action_spec.dtype}): it needs {need}")


def make_agent(algorithm: str, observation_spec, goal_spec, action_spec, *, name: str = "agent", gamma: float = 1.0,
               tau: float = 0.005, hidden: Sequence[int] = (128, 128, 128, 128), lr: float = 3e-4, alpha: float = 1.0,
               fixed_alpha: bool = True, device="cpu", compile: bool | dict | None = False, update_path: str = "fused",
               **algo_kwargs) -> Agent:
    """Build an :class:`Agent` (defaults: thesis Appendix A, Tables A.1, A.2, A.4).

    Args:
        algorithm: ``"ddqn"`` (Categorical/OneHot actions), ``"sac"``, ``"td3"`` or ``"ddpg"``
            (a continuous Bounded action spec).
        observation_spec, goal_spec: unbatched specs of ``observation`` and ``desired_goal``
            (a Composite holding those keys is accepted); their bounds scale the network inputs.
        action_spec: the unbatched action spec.
        name: used in error messages (``"high"``, ``"low"``).
        gamma, tau, hidden, lr: discount, soft-update rate, hidden widths, AdamW learning rate.
        alpha, fixed_alpha: SAC's entropy weight (thesis: fixed at 1).
        device: where the networks live.
        compile: ``torch.compile`` the update: the fused arithmetic if it applies, else
            the stock loss forward and backward (a dict: keyword arguments of ``torch.compile``,
            e.g. ``{"options": {"cpp.simdlen": 1}}``; the fused arithmetic compiles with inductor's
            C++ wrapper unless its ``options`` say otherwise: ``fused.FUSED_INDUCTOR_OPTIONS``);
            None: where a C++ compiler is present. A
            build that fails falls back to the eager update with one warning. Build times and
            when it pays: docs/speed.md and ``benchmarks/update_speed.py``.
        update_path: how updates are computed (``lrgp_torchrl.choices.UPDATE_PATHS``): ``"fused"``
            (DDQN and SAC updates and actions through :mod:`lrgp_torchrl.modules.fused`, with the
            fused AdamW kernel and one foreach soft update; other algorithms, and DDQN/SAC
            settings it does not handle, run as ``"lean"``), ``"lean"`` (the stock TorchRL loss
            module with the fused AdamW and one foreach soft update) or ``"stock"`` (the stock
            loss, ``AdamW`` and ``SoftUpdate.step`` as TorchRL ships them, for comparison).

    Algorithm options (``algo_kwargs``):
        ddqn: ``epsilon`` (initial, default 0.65: the schedule's start), ``loss_function`` ("l2").
        sac: ``loss_function`` ("l2"), ``deactivate_vmap`` (False), ``skip_done_states`` (False).
        td3: ``exploration_noise`` (0.1), ``policy_noise`` (0.2), ``noise_clip`` (0.5), all as
            fractions of the action box's half-width; ``policy_delay`` (2); ``loss_function``.
        ddpg: ``exploration_noise`` (0.1, fraction of the half-width); ``loss_function``.
        all: ``check_every`` (updates between host reads of the finiteness flag; default 1 on
            CPU, 100 elsewhere), ``weight_decay`` (AdamW default 0.01).
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} for action space {type(action_spec).__name__}; "
                         f"choose one of {list(ALGORITHMS)}")
    obs_spec = _leaf(observation_spec, "observation", "observation_spec")
    g_spec = _leaf(goal_spec, "desired_goal", "goal_spec")
    action_spec = _leaf(action_spec, "action", "action_spec")
    _check_action_space(algorithm, action_spec)
    obs_bounds = _vector_bounds(obs_spec, "observation_spec")
    goal_bounds = _vector_bounds(g_spec, "goal_spec")
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"tau must lie in [0, 1], got {tau}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
    device = torch.device(device)
    check_every = algo_kwargs.pop("check_every", None)
    weight_decay = algo_kwargs.pop("weight_decay", 0.01)
    loss_function = algo_kwargs.pop("loss_function", "l2")
    policy_delay = 1
    egreedy = None
    action_spec = action_spec.to(device)

    if algorithm == "ddqn":
        epsilon = float(algo_kwargs.pop("epsilon", 0.65))
        n = action_spec.space.n
        greedy = QValueActor(GoalConditionedMLP(obs_bounds, goal_bounds, n, hidden=hidden), in_keys=OBS_KEYS, spec=action_spec)
        egreedy = EGreedyModule(action_spec, eps_init=epsilon, eps_end=epsilon)
        policy = TensorDictSequential(greedy, egreedy)
        loss = DQNLoss(greedy, loss_function=loss_function, delay_value=True, double_dqn=True)
    else:
        low, high = bounds_of(action_spec)
        ab = (low, high)
        adim = low.numel()
        half = (high - low) / 2
        if algorithm == "sac":
            net = GoalConditionedMLP(obs_bounds, goal_bounds, 2 * adim, hidden=hidden, head=NormalParamExtractor())
            actor = ProbabilisticActor(
                TensorDictModule(net, in_keys=OBS_KEYS, out_keys=["loc", "scale"]),
                in_keys=["loc", "scale"], out_keys=["action"], spec=action_spec, distribution_class=TanhNormal,
                distribution_kwargs={"low": low.to(device), "high": high.to(device)},
                default_interaction_type=ExplorationType.RANDOM,
            )
            qnet = ValueOperator(GoalConditionedMLP(obs_bounds, goal_bounds, 1, action_bounds=ab, hidden=hidden),
                                 in_keys=OBS_KEYS + ["action"])
            loss = SACLoss(actor, qnet, num_qvalue_nets=2, loss_function=loss_function, alpha_init=alpha,
                           fixed_alpha=fixed_alpha, action_spec=action_spec,
                           deactivate_vmap=bool(algo_kwargs.pop("deactivate_vmap", False)),
                           skip_done_states=bool(algo_kwargs.pop("skip_done_states", False)))
            _ = loss.target_entropy  # materialise SACLoss's lazy buffer so that state_dicts always match
            greedy = policy = actor
        else:
            sigma = float(algo_kwargs.pop("exploration_noise", 0.1))
            if sigma < 0:
                raise ValueError(f"exploration_noise must be >= 0, got {sigma}")
            actor = Actor(GoalConditionedMLP(obs_bounds, goal_bounds, adim, hidden=hidden, head=ScaledTanh(low, high)),
                          in_keys=OBS_KEYS, spec=action_spec)
            noise = AdditiveGaussianModule(action_spec, sigma_init=sigma, sigma_end=sigma, std=half.tolist(),
                                           device=device)
            greedy, policy = actor, TensorDictSequential(actor, noise)
            qnet = ValueOperator(GoalConditionedMLP(obs_bounds, goal_bounds, 1, action_bounds=ab, hidden=hidden),
                                 in_keys=OBS_KEYS + ["action"])
            if algorithm == "td3":
                policy_noise = float(algo_kwargs.pop("policy_noise", 0.2))
                noise_clip = float(algo_kwargs.pop("noise_clip", 0.5))
                policy_delay = algo_kwargs.pop("policy_delay", 2)
                loss = TD3Loss(actor, qnet, action_spec=action_spec, num_qvalue_nets=2, loss_function=loss_function,
                               policy_noise=(policy_noise * half).to(device), noise_clip=(noise_clip * half).to(device))
            else:
                loss = DDPGLoss(actor, qnet, loss_function=loss_function, delay_actor=True, delay_value=True)
    if algo_kwargs:
        raise TypeError(f"make_agent({algorithm!r}) got unknown option(s) {sorted(algo_kwargs)}")
    loss.make_value_estimator(gamma=gamma)
    policy, greedy, loss = policy.to(device), greedy.to(device), loss.to(device)
    if egreedy is not None:
        egreedy.to(device)
    params = [p for p in loss.parameters() if p.requires_grad]
    opt_kwargs = {"fused": True} if update_path != "stock" else {}
    optimizer = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, **opt_kwargs)
    updater = SoftUpdate(loss, tau=tau)
    return Agent(name=name, algorithm=algorithm, policy=policy, greedy=greedy, loss_module=loss, optimizer=optimizer,
                 target_updater=updater, action_spec=action_spec, egreedy=egreedy, update_path=update_path,
                 compile=compile, check_every=check_every, policy_delay=policy_delay)
