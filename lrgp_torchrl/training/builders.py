"""Build a run's components from a validated config: envs, agents, replay buffers, HER, the
reachability and visited-goal tables, and the collectors. The training loop only wires these."""
from __future__ import annotations

import torch
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler

from ..data.storage import GatherTensorStorage
from ..envs import make_env
from ..modules.agents import make_agent
from ..modules.exploration import EpsilonSchedule
from ..modules.proposer import make_high_agent

__all__ = ["build_env", "build_low_agent", "build_high_agent", "build_buffer", "build_schedule",
           "build_reachability", "build_visited_goals", "build_her", "build_low_buffer"]


def env_kwargs(cfg) -> dict:
    kw = dict(cfg.env.kwargs)
    if cfg.env.size is not None:
        kw["size"] = int(cfg.env.size)
    if cfg.env.max_steps is not None:
        kw["max_steps"] = int(cfg.env.max_steps)
    return kw


def build_env(cfg, batch: int, seed: int):
    """The goal env of ``cfg.env`` with ``batch`` parallel episodes (always batched: ``[batch]``)."""
    return make_env(cfg.env.name, batch_size=(batch,), seed=seed, device=cfg.device, **env_kwargs(cfg))


def _agent_kwargs(acfg, name: str, device) -> dict:
    kw = dict(name=name, gamma=float(acfg.gamma), tau=float(acfg.tau), hidden=tuple(int(h) for h in acfg.hidden),
              lr=float(acfg.lr), device=device, compile=acfg.compile,
              update_path=str(acfg.update_path), **dict(acfg.kwargs))
    if acfg.algorithm == "sac":
        kw.update(alpha=float(acfg.alpha), fixed_alpha=bool(acfg.fixed_alpha))
    return kw


def _specs(env):
    obs = env.observation_spec["observation"][0]
    goal = env.observation_spec["desired_goal"][0]
    action = env.action_spec[0]
    return obs, goal, action


def build_low_agent(cfg, env):
    """The low agent (LRGP) or the flat agent (baselines): acts in the env's action space."""
    obs, goal, action = _specs(env)
    return make_agent(cfg.agent.low.algorithm, obs, goal, action,
                      **_agent_kwargs(cfg.agent.low, "low", cfg.device))


def build_high_agent(cfg, env):
    """The goal-proposing agent and its :class:`~lrgp_torchrl.modules.GoalProposer`."""
    obs, _, _ = _specs(env)
    return make_high_agent(cfg.agent.high.algorithm, obs, env.goal_space,
                           **_agent_kwargs(cfg.agent.high, "high", cfg.device))


def build_buffer(acfg, device, transform=None, seed: int | None = None) -> ReplayBuffer:
    """A uniform replay buffer of ``acfg.buffer_size`` transitions (TorchRL's
    LazyTensorStorage: contiguous tensors, sampled without TensorDict stacking, here with its
    cheaper batch read, :class:`~lrgp_torchrl.data.GatherTensorStorage`), with an optional
    write-side ``transform`` (e.g. :class:`~lrgp_torchrl.data.HERTransform`).

    With ``seed``, the sampler draws from a generator of its own (TorchRL's ``generator=``, saved
    in the buffer's ``state_dict``), so its draws do not depend on what else draws from torch's
    global one (a SAC update's actions): the learners then draw a level's replay batches for
    several updates at once, the same batches (:func:`~lrgp_torchrl.data.sample_batches`)."""
    generator = None if seed is None else torch.Generator(device=device).manual_seed(int(seed))
    return ReplayBuffer(storage=GatherTensorStorage(int(acfg.buffer_size), device=device),
                        sampler=RandomSampler(), batch_size=int(acfg.batch_size), transform=transform,
                        generator=generator)


def build_low_buffer(cfg, her, seed: int | None = None) -> ReplayBuffer:
    """The low level's buffer; with HER (``her``, a :class:`~lrgp_torchrl.data.HindsightExperienceReplay`
    or None) on its write side, a :class:`~lrgp_torchrl.data.HERTransform` around it: the steps of
    unfinished episodes wait there, finished ones are written with their relabelled copies (the
    hierarchical collector finds the transform on the buffer)."""
    from ..data.her import HERTransform

    return build_buffer(cfg.agent.low, cfg.device, transform=None if her is None else HERTransform.wrapping(her),
                        seed=seed)


def build_schedule(cfg) -> EpsilonSchedule:
    ex = cfg.exploration
    if ex.schedule == "exponential":
        return EpsilonSchedule("exponential", start=ex.start, end=ex.end, decay=ex.decay)
    return EpsilonSchedule("linear", points=[tuple(p) for p in ex.points])


def build_reachability(cfg, env):
    from ..data.reachability import MLPReachability, TabularReachability

    discrete = env.state_space.discrete
    state_space = env.state_space if discrete else env.goal_space
    if cfg.lrgp.reachability == "table":
        return TabularReachability(state_space, env.goal_space,
                                   capacity=None if discrete else int(cfg.lrgp.reachability_capacity),
                                   device=cfg.device)
    return MLPReachability(state_space, env.goal_space, device=cfg.device)


def build_visited_goals(cfg, env):
    from ..data.visited_goals import VisitedGoals

    if not cfg.lrgp.visited_goals:
        return None
    return VisitedGoals(env.goal_space, capacity=None if env.goal_space.discrete
                        else int(cfg.lrgp.reachability_capacity), device=cfg.device)


def build_her(cfg, env, seed: int):
    from ..config import uses_her
    from ..data.her import HindsightExperienceReplay

    if not uses_her(cfg.algorithm):
        return None
    g = torch.Generator(device=cfg.device)
    g.manual_seed(seed)
    return HindsightExperienceReplay(env.goal_achieved, env.batch_size[0], env.max_episode_steps,
                                     strategy=cfg.her.strategy, n_relabel=int(cfg.her.n_relabel),
                                     generator=g, device=cfg.device)
