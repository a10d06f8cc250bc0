"""Fused update arithmetic for the stock ``DQNLoss(double_dqn=True)`` and ``SACLoss`` (thesis
Appendix A settings: l2 critic loss, fixed or learned alpha, one-step TD targets on ``terminated``).

Why this exists: LRGP's 10 updates per training episode (5 per level, batch 256, 4 x 128 MLPs) are
most of its wall-clock time, and on a CPU most of a stock update is per-op overhead, not
arithmetic: ``SACLoss`` runs 8 MLP passes (actor on s and s'; two critics on (s, a), (s', a') and
(s, a~)) through TensorDict modules, vmap and distribution objects. The functions here compute the
same losses from the *same parameter tensors* the stock loss module owns (so the optimiser, the
soft target update, ``state_dict`` and checkpoints are unchanged), with fewer, larger ops:

- the two critics are one ensemble: ``SACLoss`` already stores their parameters stacked
  ``[2, out, in]``, so each layer of both critics is one ``baddbmm``;
- the actor runs once on ``[s; s']`` (batch 2B);
- DDQN's online and target passes on s' run without a graph;
- the gradients are computed by hand, without autograd (:func:`_mlp_backward`: the chain rule
  through the ReLU layers, two matrix products per layer; then SAC's min over critics, tanh
  squashing and biased softplus), and written into the parameters' ``.grad``: autograd would
  record and replay ~200 small graph nodes per SAC update, bookkeeping that on a CPU costs a
  sizeable share of the arithmetic itself.

``tests/test_fused.py`` checks that the losses and every parameter's gradient equal the stock
modules' on the same batch and the same random numbers (the critics' target actions are drawn
first, then the actor's, as ``SACLoss.forward`` does). What the stock losses do beyond the
arithmetic is not repeated: they also write a ``td_error`` priority into the sampled batch, which
only prioritised replay reads (not used by LRGP). ``benchmarks/update_speed.py`` measures the gain.
With ``compile=True`` the arithmetic of each class, :func:`_ddqn_compute` and :func:`_sac_compute`
(parameter and batch tensors and plain values in, losses and gradients out, no side effects), runs
under ``torch.compile`` (:func:`_maybe_compile`).

Supported: a :class:`~lrgp_torchrl.modules.networks.GoalConditionedMLP` with ReLU activations
behind each network, as :func:`~lrgp_torchrl.modules.agents.make_agent` builds them;
:func:`fused_update` raises for anything else, naming the setting (:func:`unsupported_reason`), and
an agent then runs the stock loss, saying so once in the log.
"""
from __future__ import annotations

import logging
import math
from typing import NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor
from tensordict.nn.utils import biased_softplus
from torch import nn
from torchrl.modules import TanhNormal
from torchrl.objectives import DQNLoss, SACLoss

from ..utils import compile_cache
from .networks import GoalConditionedMLP

_log = logging.getLogger(__name__)


def safe_tanh(u: torch.Tensor) -> torch.Tensor:
    """The forward of torchrl's ``safetanh_noeps`` (``TanhNormal``'s squashing: tanh clamped to
    +-(1 - the dtype's resolution)), without its ``autograd.Function``: the fused arithmetic writes
    its gradients by hand, and ``Function.apply`` binds its arguments through ``inspect.signature``
    on every call, a quarter of a millisecond here, which one-env ticks pay per proposal and action.
    ``tests/test_fused.py`` checks it equal to torchrl's."""
    lim = 1.0 - torch.finfo(u.dtype).resolution
    return u.tanh().clamp(-lim, lim)


__all__ = ["fused_update", "unsupported_reason", "FusedDDQN", "FusedSAC"]


def _mlp_of(module: nn.Module) -> GoalConditionedMLP | None:
    found = [m for m in module.modules() if isinstance(m, GoalConditionedMLP)]
    return found[0] if len(found) == 1 else None


def _plain_relu_mlp(mlp: GoalConditionedMLP) -> bool:
    layers = list(mlp.net)
    linear = [m for m in layers if isinstance(m, nn.Linear)]
    relus = [m for m in layers if isinstance(m, nn.ReLU)]
    return len(relus) == len(linear) - 1 and all(isinstance(layers[2 * i + 1], nn.ReLU) for i in range(len(relus)))


def _layers(params: TensorDictBase, mlp_prefix: tuple) -> tuple[list, torch.Tensor, torch.Tensor]:
    """The ``(weight, bias)`` tensors of an MLP's linear layers, in order, and its input scale and
    offset, read from a loss module's parameter TensorDict (the tensors themselves, not copies)."""
    net = params.get((*mlp_prefix, "net"))
    idx = sorted(int(k) for k in net.keys() if isinstance(net.get(k), TensorDictBase) and "weight" in net.get(k).keys())
    layers = [(net.get((str(i), "weight")), net.get((str(i), "bias"))) for i in idx]
    return layers, params.get((*mlp_prefix, "scale")), params.get((*mlp_prefix, "offset"))


def _prefix(params: TensorDictBase) -> tuple:
    for key in params.keys(True, True):
        key = key if isinstance(key, tuple) else (key,)
        if key[-1] == "offset":
            return key[:-1]
    raise KeyError("no GoalConditionedMLP input scaling ('offset') among the loss module's parameters")


def _mlp(x: torch.Tensor, layers, scale, offset) -> torch.Tensor:
    """``GoalConditionedMLP.forward`` on a concatenated input, plain tensors: one ``addmm`` per
    layer, or for an ensemble with stacked parameters (``[E, out, in]``; ``x`` of shape
    ``[E, B, in]``, or ``[B, in]`` shared by all members) one ``baddbmm`` per layer for all members."""
    return _mlp_cached(x, layers, scale, offset)[0]


def _mlp_cached(x: torch.Tensor, layers, scale, offset):
    """:func:`_mlp`, also returning each layer's input (the scaled input, then the ReLU outputs)
    for :func:`_mlp_backward`."""
    ensemble = layers[0][0].dim() == 3
    if ensemble:
        if x.dim() == 2:
            x = x.expand(scale.shape[0], *x.shape)
        scale, offset = scale.unsqueeze(1), offset.unsqueeze(1)
    x = torch.addcmul(offset, x, scale)
    inputs = [x]
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        # F.linear is addmm(b, x, w.t()) for a 2-d x (ATen's linear), the same product bitwise, in one
        # call: half the time of the two from Python at B = 1 (4.6 against 9.4 us here)
        x = torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2)) if ensemble else nn.functional.linear(x, w, b)
        if i < last:
            x = x.relu_()
            inputs.append(x)
    return x, inputs


def _mlp_backward(grad: torch.Tensor, inputs: list, layers, weights: bool = True, input_cols: int = 0,
                  scale: torch.Tensor | None = None):
    """Backpropagate ``grad`` (d loss / d output of :func:`_mlp_cached`) through the layers.

    ``weights``: return the ``(d weight, d bias)`` of every layer (else skip them: the parameters
    are constants of this loss). ``input_cols > 0``: also return
    d loss / d (the last ``input_cols`` columns of the raw input, before the input ``scale``),
    summed over ensemble members.
    """
    ensemble = layers[0][0].dim() == 3
    grads = [None] * len(layers)
    dz = grad
    for i in range(len(layers) - 1, -1, -1):
        w, _ = layers[i]
        h = inputs[i]
        if weights:
            if ensemble:
                grads[i] = (torch.bmm(dz.transpose(1, 2), h), dz.sum(1))
            else:
                grads[i] = (torch.mm(dz.t(), h), dz.sum(0))
        if i > 0:
            dh = torch.bmm(dz, w) if ensemble else torch.mm(dz, w)
            dz = torch.ops.aten.threshold_backward(dh, h, 0.0)  # ReLU: pass where the output was > 0
    dx = None
    if input_cols:
        w, scale = layers[0][0][..., -input_cols:], scale[..., -input_cols:]
        dx = torch.bmm(dz, w).mul_(scale.unsqueeze(1)).sum(0) if ensemble else torch.mm(dz, w).mul_(scale)
    return grads, dx


def _set_grads(layers, grads):
    """Write (accumulate) the gradients of :func:`_mlp_backward` into the parameters' ``.grad``."""
    for (w, b), (dw, db) in zip(layers, grads):
        for p, g in ((w, dw), (b, db)):
            if p.grad is None:
                p.grad = g
            else:
                p.grad.add_(g)


def _batch_tensors(batch: TensorDictBase):
    nxt = batch.get("next")
    obs = torch.cat([batch.get("observation"), batch.get("desired_goal")], -1)
    nobs = torch.cat([nxt.get("observation"), nxt.get("desired_goal")], -1)
    reward = nxt.get("reward")
    terminated = nxt.get("terminated")
    if reward.dim() == 1:
        reward = reward.unsqueeze(-1)
    if terminated.dim() == 1:
        terminated = terminated.unsqueeze(-1)
    return obs, nobs, batch.get("action"), reward, terminated


def _bootstraps(terminated: torch.Tensor) -> bool:
    """Whether a batch's targets need the next states: False when every transition is terminal,
    as those of a Monte Carlo high level (Section 4.3.2), whose target is then the reward. A
    Python bool (one host read per update), so the compiled update specialises on it."""
    return not bool(terminated.all())


def _ddqn_compute(online, target_net, obs, nobs, action, reward, terminated, gamma: torch.Tensor, one_hot: bool,
                  bootstrap: bool = True):
    """:class:`FusedDDQN`'s loss and the online network's ``(d weight, d bias)`` per layer, from the
    online and target networks' ``(layers, scale, offset)`` (:func:`_layers`) and the batch: a
    function of tensors and plain values only, no side effects (what ``compile=True`` hands to
    ``torch.compile``, and what :mod:`~lrgp_torchrl.utils.compile_cache` can store).
    ``bootstrap=False`` (:func:`_bootstraps`): the target is the reward, without the next states'
    forward passes."""
    if bootstrap:
        next_action = _mlp(nobs, *online).argmax(-1, keepdim=True)
        next_value = _mlp(nobs, *target_net).gather(-1, next_action)
        target = torch.where(terminated, 0.0, next_value).mul_(gamma).add_(reward)
    else:
        target = reward
    layers, scale, offset = online
    q, inputs = _mlp_cached(obs, layers, scale, offset)
    if one_hot:
        mask = action.to(q.dtype)
    else:
        index = action.long().unsqueeze(-1) if action.dim() == q.dim() - 1 else action.long()
        mask = torch.zeros_like(q).scatter_(-1, index, 1.0)
    err = (q * mask).sum(-1, keepdim=True) - target
    loss = err.pow(2).mean()
    # d loss / d q: 2 (Q(s)[a] - y) / n at the taken action, 0 elsewhere
    grads, _ = _mlp_backward(mask * err.mul(2.0 / err.shape[0]), inputs, layers)
    return loss, grads


class FusedDDQN:
    """Double DQN's loss (``DQNLoss(double_dqn=True, loss_function="l2")``): ``(Q(s)[a] - y)^2``
    averaged, ``y = r + gamma (1 - terminated) Q_target(s')[argmax_a Q(s')]`` (thesis Table A.1)."""

    def __init__(self, loss: DQNLoss, compile: bool | dict = False):
        self.loss = loss
        self._compute = _maybe_compile(_ddqn_compute, compile, store=True)
        self.refresh()

    def refresh(self):
        """Re-read the parameter tensors (after the module was moved or its tensors replaced)."""
        p, t = self.loss.value_network_params, self.loss.target_value_network_params
        self.online = _layers(p, _prefix(p))
        self.target = _layers(t, _prefix(t))
        self.one_hot = self.loss.action_space != "categorical"
        self.n_actions = self.online[0][-1][0].shape[0]

    def act(self, x: torch.Tensor, explore: bool, eps: torch.Tensor | None) -> dict:
        """``QValueActor`` (+ ``EGreedyModule`` if ``explore``) on a concatenated input ``[n, F]``:
        the greedy action, or with probability ``eps`` a uniform one (same random draws, in the
        same order, as the stock modules), with the entries ``QValueActor`` writes besides."""
        q = _mlp(x, *self.online)
        greedy = q.argmax(-1)
        action = greedy
        if explore and eps is not None:
            # sizes as ints, not a torch.Size: the same draws, parsed in a third of the time
            explore_mask = torch.rand(*greedy.shape, device=eps.device) < eps
            uniform = torch.randint(0, self.n_actions, (*greedy.shape,), device=greedy.device)
            action = torch.where(explore_mask, uniform, greedy)
        return {"action": action, "action_value": q, "chosen_action_value": q.gather(-1, greedy.unsqueeze(-1))}

    def __call__(self, batch: TensorDictBase, with_actor: bool = True):
        obs, nobs, action, reward, terminated = _batch_tensors(batch)
        with torch.no_grad():
            loss, grads = self._compute(self.online, self.target, obs, nobs, action, reward, terminated,
                                        self.loss.value_estimator.gamma, self.one_hot, _bootstraps(terminated))
        _set_grads(self.online[0], grads)
        return TensorDict(loss=loss), loss


class _SACNets(NamedTuple):
    """What :func:`_sac_compute` reads of :class:`FusedSAC`'s networks: the actor's, the critics'
    and the target critics' ``(layers, scale, offset)`` (:func:`_layers`; the critics stacked
    ``[2, ...]``), the action box's centre and half-width, and the actor's scale mapping
    (``NormalParamExtractor``'s biased softplus) with the box's log-Jacobian. Tensors and plain
    values only: an argument of the compiled (and stored, :mod:`~lrgp_torchrl.utils.compile_cache`)
    arithmetic."""

    actor: tuple
    critic: tuple
    target: tuple
    loc: torch.Tensor
    half: torch.Tensor
    scale_bias: float
    scale_min: float
    log_half_sum: float


def _loc_scale(out: torch.Tensor, scale_bias: float, scale_min: float):
    """``NormalParamExtractor`` on the actor's raw output: the mean and the biased-softplus scale."""
    mean, raw_scale = out.chunk(2, -1)
    return mean, nn.functional.softplus(raw_scale + scale_bias) + scale_min


def _sample(nets: _SACNets, out: torch.Tensor, noise: torch.Tensor):
    """Reparameterised action and its log-probability from the actor's raw output, with the
    squashed ``t = tanh(mean + std noise)`` and ``std`` that the gradients need."""
    mean, std = _loc_scale(out, nets.scale_bias, nets.scale_min)
    u = torch.addcmul(mean, std, noise)
    t = safe_tanh(u)
    action = torch.addcmul(nets.loc, t, nets.half)
    # Normal log-density of u, minus log|d action / d u| (tanh: 2 (log 2 - u - softplus(-2u)))
    log_prob = (-0.5 * noise.pow(2) - std.log() - 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(-1)
    log_prob = log_prob - (0.5 * math.log(2 * math.pi) * noise.shape[-1] + nets.log_half_sum)
    return action, log_prob, t, std


def _sac_compute(nets: _SACNets, obs, nobs, action, reward, terminated, next_noise, noise, alpha, gamma: torch.Tensor,
                 with_actor: bool, bootstrap: bool = True):
    """:class:`FusedSAC`'s losses (its docstring; ``(actor, critic, entropy)``) and their gradients by
    hand (``(d weight, d bias)`` per layer of the critics, and of the actor if ``with_actor``,
    else ``None``): the chain rule through the ReLU MLPs (:func:`_mlp_backward`), the critics'
    min, tanh and the biased softplus. Tensors and plain values in, tensors out, no side effects
    (what ``compile=True`` hands to ``torch.compile``). ``tests/test_fused.py`` checks every gradient
    against the stock ``SACLoss`` under autograd."""
    n, dim = obs.shape[0], noise.shape[-1]
    actor_layers, critic_layers = nets.actor[0], nets.critic[0]
    if bootstrap:
        out, actor_inputs = _mlp_cached(torch.cat([obs, nobs]), *nets.actor)
        next_action, next_log_prob, _, _ = _sample(nets, out[n:], next_noise)
        next_q = _mlp(torch.cat([nobs, next_action], -1), *nets.target)  # [2, n, 1]
        next_value = (next_q - alpha * next_log_prob.unsqueeze(-1)).amin(0)
        target = torch.where(terminated, 0.0, next_value).mul_(gamma).add_(reward)
    else:
        # every transition terminal (:func:`_bootstraps`): no next-state actions or target critics
        out, actor_inputs = _mlp_cached(obs, *nets.actor)
        target = reward
    # critics: sum_i mean (Q_i(s, a) - y)^2
    pred, critic_inputs = _mlp_cached(torch.cat([obs, action], -1), *nets.critic)
    err = pred - target
    loss_qvalue = err.pow(2).sum(0).mean()
    critic_grads, _ = _mlp_backward(err.mul(2.0 / n), critic_inputs, critic_layers)
    # actor: mean(alpha log pi(a~|s) - min_i Q_i(s, a~)), a~ = loc + half tanh(mean + std noise)
    new_action, log_prob, t, std = _sample(nets, out[:n], noise)
    q_new, q_inputs = _mlp_cached(torch.cat([obs, new_action], -1), *nets.critic)
    q_min = q_new.amin(0, keepdim=True)
    loss_actor = (alpha * log_prob - q_min.view(n)).mean()
    actor_grads = None
    if with_actor:
        # d/dQ_i of -min_i Q_i / n: -1/n at the minimum (split evenly between ties, as amin does)
        at_min = (q_new == q_min).to(q_new.dtype)
        _, d_action = _mlp_backward(at_min.div_(at_min.sum(0, keepdim=True)).mul_(-1.0 / n), q_inputs,
                                    critic_layers, weights=False, input_cols=dim, scale=nets.critic[1])
        # u -> action (tanh onto the box), u -> log pi (d/du of -log(1 - tanh(u)^2) is 2 tanh(u)),
        # std -> log pi (-log std) and u = mean + std noise
        coef = alpha / n
        d_u = torch.addcmul(t.mul(2.0 * coef), d_action * nets.half, 1.0 - t * t)
        d_std = torch.addcmul(-coef / std, d_u, noise)
        d_raw = d_std.mul_(torch.sigmoid(out[:n, dim:] + nets.scale_bias))  # d softplus(raw + bias)
        actor_grads, _ = _mlp_backward(torch.cat([d_u, d_raw], -1), [h[:n] for h in actor_inputs], actor_layers)
    return (loss_actor, loss_qvalue, -log_prob.mean()), critic_grads, actor_grads


class FusedSAC:
    """SAC's losses (``SACLoss`` v2 with an l2 critic loss, thesis Table A.2):

    - critics: ``sum_i (Q_i(s, a) - y)^2`` averaged, ``y = r + gamma (1 - terminated)
      (min_i Q_target_i(s', a') - alpha log pi(a'|s'))``, ``a' ~ pi(.|s')``;
    - actor: ``alpha log pi(a~|s) - min_i Q_i(s, a~)`` averaged, ``a~ ~ pi(.|s)`` reparameterised,
      the critics' parameters detached;
    - with a learned alpha (``fixed_alpha=False``, SAC's automatic entropy tuning): ``-log(alpha)
      (log pi(a~|s) + target_entropy)`` averaged, the log-probability detached, whose gradient
      ``-(mean log pi + target_entropy)`` is written into ``log_alpha.grad``;

    with the stock actor's distribution: ``NormalParamExtractor``'s biased softplus scale and a
    ``TanhNormal`` (safe tanh) mapped onto the action box. A batch whose every transition is
    terminal (LRGP's Monte Carlo high level, Section 4.3.2) has ``y = r``: its update skips the
    next states' actions and target critics (the same losses and gradients, about 15% less time).
    """

    def __init__(self, loss: SACLoss, compile: bool | dict = False):
        self.loss = loss
        self._compute = _maybe_compile(_sac_compute, compile, store=True)
        extractor = [m for m in loss.actor_network.modules() if isinstance(m, NormalParamExtractor)]
        mapping = extractor[0].scale_mapping
        dist_kwargs = loss.actor_network.module[-1].distribution_kwargs
        low, high = dist_kwargs["low"], dist_kwargs["high"]
        half = (high - low) / 2
        #: the action box and the scale mapping, fixed at construction (refresh re-reads the networks)
        self._box = ((high + low) / 2, half, float(mapping.bias), float(mapping.min_val), float(torch.log(half).sum()))
        self.learn_alpha = not loss.fixed_alpha
        self.refresh()

    def refresh(self):
        """Re-read the parameter tensors (after the module was moved or its tensors replaced) into
        :attr:`nets`, everything the arithmetic reads."""
        loss = self.loss
        a, q, t = loss.actor_network_params, loss.qvalue_network_params, loss.target_qvalue_network_params
        actor = _layers(a, _prefix(a))
        device = actor[0][0][0].device
        loc, half, scale_bias, scale_min, log_half_sum = self._box
        self.nets = _SACNets(actor, _layers(q, _prefix(q)), _layers(t, _prefix(t)), loc.to(device), half.to(device),
                             scale_bias, scale_min, log_half_sum)

    def act(self, x: torch.Tensor, explore: bool, eps=None) -> dict:
        """The stock ``ProbabilisticActor`` on a concatenated input ``[n, F]``: a ``TanhNormal``
        sample if ``explore`` (the same draw as its ``rsample``), else its deterministic sample
        (the mean pushed through tanh and the box), with the ``loc`` and ``scale`` it writes."""
        nets = self.nets
        mean, std = _loc_scale(_mlp(x, *nets.actor), nets.scale_bias, nets.scale_min)
        u = torch.addcmul(mean, std, torch.randn(mean.shape, device=mean.device, dtype=mean.dtype)) if explore else mean
        return {"action": torch.addcmul(nets.loc, safe_tanh(u), nets.half), "loc": mean, "scale": std}

    def __call__(self, batch: TensorDictBase, with_actor: bool = True):
        """The losses of ``batch`` and their gradients, written into the parameters' ``.grad``
        (computed by hand, see :func:`_sac_compute`); returns ``(losses, total)`` like the stock path."""
        obs, nobs, action, reward, terminated = _batch_tensors(batch)
        shape = (obs.shape[0], self.nets.loc.shape[-1])
        # the stock loss draws the next-state actions first, then the actor's
        next_noise = torch.randn(shape, device=obs.device, dtype=obs.dtype)
        noise = torch.randn(shape, device=obs.device, dtype=obs.dtype)
        log_alpha = self.loss.log_alpha
        with torch.no_grad():
            alpha = log_alpha.detach().exp()
            losses, critic_grads, actor_grads = self._compute(
                self.nets, obs, nobs, action, reward, terminated, next_noise, noise, alpha,
                self.loss.value_estimator.gamma, with_actor, _bootstraps(terminated))
        if actor_grads is not None:
            _set_grads(self.nets.actor[0], actor_grads)
        _set_grads(self.nets.critic[0], critic_grads)
        out = TensorDict(loss_actor=losses[0], loss_qvalue=losses[1], entropy=losses[2], alpha=alpha)
        total = out["loss_qvalue"] + out["loss_actor"] if with_actor else out["loss_qvalue"]
        if self.learn_alpha:
            # SACLoss._alpha_loss: -log_alpha (log pi + target_entropy), log pi detached; the stock
            # total includes it whether or not the actor steps
            gap = self.loss.target_entropy - losses[2]  # mean(log pi) + target_entropy (entropy = -mean log pi)
            loss_alpha = (-log_alpha.detach() * gap).reshape(())
            out.set("loss_alpha", loss_alpha)
            total = total + loss_alpha
            grad = (-gap).reshape(log_alpha.shape).to(log_alpha.dtype)
            if log_alpha.grad is None:
                log_alpha.grad = grad.clone()
            else:
                log_alpha.grad.add_(grad)
        return out, total


def compiler_available() -> str | None:
    """The C++ compiler inductor would build CPU kernels with (``$CXX``, else the first of
    ``g++``, ``c++``, ``clang++`` on the PATH), or None: where there is none, ``compile=None``
    (auto) runs eagerly."""
    import os
    import shutil

    for name in (os.environ.get("CXX"), "g++", "c++", "clang++"):
        if name and (path := shutil.which(name)):
            return path
    return None


def resolve_compile(compile: bool | dict | None) -> bool | dict:
    """``compile`` with None (auto) resolved: compile where a C++ compiler is present."""
    if compile is None:
        return compiler_available() is not None
    return compile


_UNSET = object()


def _call_key(args: tuple) -> tuple:
    """A cheap key of a call's arguments for :class:`_CompiledOrEager`'s stored functions: the
    top-level tensors' shapes and plain values (nested inputs, such as the networks' parameters,
    are left to the stored function's own guards)."""
    return tuple(a.shape if isinstance(a, torch.Tensor) else a if isinstance(a, (bool, int, float, str)) else type(a)
                 for a in args)


class _CompiledOrEager:
    """``torch.compile(fn)``, falling back to ``fn`` itself for good, with one warning, if the
    first call fails to build (no working compiler, an unsupported op): a run never dies of the
    compiler. A failure of ``fn`` itself raises again from the eager call.

    ``store=True`` (pure functions of tensors and plain values: :func:`_ddqn_compute`,
    :func:`_sac_compute`): each new call signature first tries a compiled function stored on disk
    by an earlier run (:func:`lrgp_torchrl.utils.compile_cache.load_or_build`: no dynamo tracing
    at start-up), or builds and stores one; where that fails, or its guards reject a call, the
    ordinary compiled function runs instead."""

    def __init__(self, fn, store: bool = False, **kwargs):
        self.eager, self.compiled, self._checked = fn, torch.compile(fn, **kwargs), False
        self._compile_kwargs = kwargs
        #: stored compiled functions by call signature (None: none for it), or None without store
        self._stored: dict | None = {} if store else None

    def __call__(self, *args, **kwargs):
        if self._stored is not None and not kwargs and self.compiled is not self.eager:
            key = _call_key(args)
            stored = self._stored.get(key, _UNSET)
            if stored is _UNSET:
                stored = self._stored[key] = compile_cache.load_or_build(self.eager, self._compile_kwargs, args)
            if stored is not None:
                try:
                    return stored(*args)
                except Exception as err:  # noqa: BLE001  (a guard that does not hold; fn is pure: run it again below)
                    _log.debug("stored compiled %s not used (%s: %s)", self.eager.__name__, type(err).__name__,
                               str(err).splitlines()[0] if str(err) else "")
                    self._stored[key] = None
        if self._checked:
            return self.compiled(*args, **kwargs)
        try:
            out = self.compiled(*args, **kwargs)
        except Exception as err:  # noqa: BLE001  (inductor raises many kinds; the eager call re-raises real errors)
            _log.warning("torch.compile failed (%s: %s); this update runs eagerly", type(err).__name__,
                         str(err).splitlines()[0] if str(err) else "")
            self.compiled = self.eager
            out = self.eager(*args, **kwargs)
        self._checked = True
        return out


def _maybe_compile(fn, compile: bool | dict | None, store: bool = False):
    """``fn`` itself, or ``torch.compile(fn)`` (whole graph, static shapes: the replay batch size
    is fixed) with ``compile``'s keyword arguments if it is a dict, falling back to ``fn`` if the
    build fails (:class:`_CompiledOrEager`); None: compile where a C++ compiler is present.
    Compiling the fused arithmetic lets inductor fuse its elementwise ops (ReLU masks, the tanh and
    softplus terms) around the matrix products (docs/speed.md has the measured gain)."""
    compile = resolve_compile(compile)
    if not compile:
        return fn
    kwargs = {"fullgraph": True, "dynamic": False, **(compile if isinstance(compile, dict) else {})}
    if "mode" not in kwargs:  # (torch.compile takes a mode or options, not both)
        kwargs["options"] = {**FUSED_INDUCTOR_OPTIONS, **kwargs.get("options", {})}
    return _CompiledOrEager(fn, store=store, **kwargs)


#: inductor options of the compiled fused arithmetic (a ``compile`` dict's own ``options`` win):
#: ``cpp_wrapper`` makes the code that calls the kernels and matrix products one compiled C++
#: function instead of a generated Python module: the same kernels, bitwise the same losses and
#: parameters (tests/test_compile_cache.py), 5-7% less time per update on the 2-core AMD EPYC, and
#: no longer to build or load (docs/speed.md, "The C++ wrapper of the compiled updates")
FUSED_INDUCTOR_OPTIONS = {"cpp_wrapper": True}


def unsupported_reason(loss) -> str | None:
    """Why :func:`fused_update` cannot compute ``loss``'s update (the setting at fault, named),
    or None if it can: ``DQNLoss`` double DQN or ``SACLoss`` v2 (fixed alpha, or learned without
    alpha bounds) with an l2 loss, TD(0) targets, mean reduction, the default tensor keys, no
    prioritised weights, and plain ReLU ``GoalConditionedMLP`` networks, as :func:`make_agent`
    builds them."""
    from torchrl.objectives.value import TD0Estimator

    name = type(loss).__name__
    if not isinstance(loss, (DQNLoss, SACLoss)):
        return f"{name} (only DQNLoss and SACLoss have a fused update)"
    if not isinstance(getattr(loss, "_value_estimator", None), TD0Estimator):
        return f"value estimator {type(getattr(loss, '_value_estimator', None)).__name__} (needs TD0)"
    if loss.loss_function != "l2":
        return f"loss_function={loss.loss_function!r} (needs 'l2')"
    if getattr(loss, "reduction", "mean") != "mean":
        return f"reduction={loss.reduction!r} (needs 'mean')"
    if getattr(loss, "use_prioritized_weights", False) not in (False, "auto"):
        return "use_prioritized_weights (needs uniform weights)"
    defaults = type(loss.tensor_keys)()
    changed = [k for k in vars(defaults) if getattr(loss.tensor_keys, k) != getattr(defaults, k)]
    if changed:
        return f"custom tensor_keys {changed} (the fused update reads the default keys)"
    if isinstance(loss, DQNLoss):
        if not loss.double_dqn:
            return "double_dqn=False (needs double DQN)"
        if loss.action_space not in ("categorical", "one_hot", "one-hot"):
            return f"action_space={loss.action_space!r} (needs categorical or one-hot)"
        mlp = _mlp_of(loss.value_network)
        if mlp is None or not _plain_relu_mlp(mlp):
            return "a value network that is not one plain ReLU GoalConditionedMLP"
        return None
    # SACLoss says which version it is (v1: with a state-value network) only in its private
    # _version (torchrl 0.15 has no public attribute for it)
    if loss._version != 2:
        return "SACLoss v1 (a value network; needs v2)"
    if loss.skip_done_states:
        return "skip_done_states=True"
    if not loss.fixed_alpha and (loss.min_log_alpha is not None or loss.max_log_alpha is not None):
        return "min_alpha/max_alpha bounds on a learned alpha"
    if any(m is None or not _plain_relu_mlp(m) for m in (_mlp_of(loss.actor_network), _mlp_of(loss.qvalue_network))):
        return "an actor or critic that is not one plain ReLU GoalConditionedMLP"
    head = loss.actor_network.module[-1]
    kwargs = getattr(head, "distribution_kwargs", {})
    extractors = [m for m in loss.actor_network.modules() if isinstance(m, NormalParamExtractor)]
    if (getattr(head, "distribution_class", None) is not TanhNormal or set(kwargs) != {"low", "high"}
            or len(extractors) != 1 or not isinstance(extractors[0].scale_mapping, biased_softplus)):
        return "an actor other than a biased-softplus TanhNormal on a box"
    return None


def fused_update_or_reason(loss, compile: bool | dict | None = False) -> FusedDDQN | FusedSAC | str:
    """The fused update of ``loss``, or the reason it has none (:func:`unsupported_reason`),
    checking once."""
    reason = unsupported_reason(loss)
    if reason is not None:
        return reason
    return FusedDDQN(loss, compile) if isinstance(loss, DQNLoss) else FusedSAC(loss, compile)


def fused_update(loss, compile: bool | dict | None = False) -> FusedDDQN | FusedSAC:
    """The fused update for a stock loss module :func:`make_agent` builds (see
    :func:`unsupported_reason` for what is covered). ``compile``: ``torch.compile`` its arithmetic
    (a dict: keyword arguments of ``torch.compile``).

    Raises:
        ValueError: naming the setting it does not handle (it would compute a wrong update).
    """
    out = fused_update_or_reason(loss, compile)
    if isinstance(out, str):
        raise ValueError(f"fused_update does not handle {out}; use the stock loss module (update_path='lean')")
    return out
