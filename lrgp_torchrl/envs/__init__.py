"""Goal environments (docs/design.md, "Contracts") and :func:`make_env`, which builds any of them by
its ``conf/env`` name."""
from __future__ import annotations

import inspect
from typing import Callable

from .base import GoalEnv
from .goal_space import Space, normalize_angle
from .minigrid import SimpleMiniGridEnv

__all__ = ["GoalEnv", "Space", "normalize_angle", "SimpleMiniGridEnv", "make_env", "register_env", "ENVS",
           "GymGoalEnv", "make_gym_goal_env", "GoalPendulumEnv"]


def __getattr__(name):
    # imported on first use: the gymnasium adapter and the Pendulum are not needed to train on grids
    if name in ("GymGoalEnv", "make_gym_goal_env"):
        from . import gym_adapter

        return getattr(gym_adapter, name)
    if name == "GoalPendulumEnv":
        from .pendulum import GoalPendulumEnv

        return GoalPendulumEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

#: name -> (factory, default kwargs). The defaults are the thesis's (Section 5.1, Appendix A).
ENVS: dict[str, tuple[Callable[..., GoalEnv], dict]] = {}


def register_env(name: str, factory: Callable[..., GoalEnv], **defaults):
    """Register a goal-env factory under ``name`` (usable by :func:`make_env` and ``env=name``)."""
    ENVS[name] = (factory, defaults)


register_env("minigrid_empty", SimpleMiniGridEnv, size=15, layout="empty")
register_env("minigrid_fourrooms", SimpleMiniGridEnv, size=15, layout="fourrooms")


def _lazy_pendulum(**kwargs):
    from .pendulum import GoalPendulumEnv

    return GoalPendulumEnv(**kwargs)


register_env("pendulum", _lazy_pendulum)


def make_env(name: str, batch_size=(), seed: int | None = None, device="cpu", **kwargs) -> GoalEnv:
    """Build the goal env registered as ``name`` (``minigrid_empty``, ``minigrid_fourrooms``,
    ``pendulum``, ...); ``kwargs`` override its defaults (e.g. ``size=7``). ``batch_size``: ``()``
    for one env, ``(B,)`` (or the int ``B``) for B envs stepped as one batch."""
    if isinstance(batch_size, int) and not isinstance(batch_size, bool):
        batch_size = (batch_size,)
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; known envs: {', '.join(sorted(ENVS))}")
    factory, defaults = ENVS[name]
    params = {**defaults, **kwargs}
    target = factory
    if name == "pendulum":
        from .pendulum import GoalPendulumEnv as target
    # torchrl's env metaclass hides __init__'s signature behind (*args, **kwargs): read __init__
    sig = inspect.signature(target.__init__ if isinstance(target, type) else target)
    names = set(sig.parameters) - {"self"}
    if not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        unknown = sorted(set(params) - names)
        if unknown:
            raise TypeError(f"env {name!r} has no option(s) {unknown}; it takes "
                            f"{sorted(names - {'batch_size', 'seed', 'device'})}")
    return factory(batch_size=batch_size, seed=seed, device=device, **params)
