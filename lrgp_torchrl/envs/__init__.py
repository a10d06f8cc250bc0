"""Goal environments (docs/design.md, "Contracts") and :func:`make_env`, which builds any of them by
its ``conf/env`` name."""
from __future__ import annotations

import inspect
from typing import Callable

import torch

from .base import GoalEnv
from .goal_space import Space, normalize_angle
from .minigrid import SimpleMiniGridEnv

__all__ = ["GoalEnv", "Space", "normalize_angle", "SimpleMiniGridEnv", "make_env", "register_env", "ENVS",
           "GymGoalEnv", "make_gym_goal_env", "GoalPendulumEnv", "make_pointmaze"]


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


def make_pointmaze(maze: str = "UMaze", *, batch_size=(), seed: int | None = None, device="cpu",
                   max_steps: int | None = None, goal_tolerance: float = 0.45, **make_kwargs) -> GoalEnv:
    """gymnasium-robotics ``PointMaze_<maze>-v3`` through :func:`make_gym_goal_env`, as a
    terminating goal task (``continuing_task=False``; achieved within 0.45, PointMaze's own
    threshold, which is also the goal space's tolerance for reachability look-ups). The goal space
    is bounded by the maze's free area (PointMaze's ``desired_goal`` box is unbounded, and a goal
    proposer needs a bounded action space). Needs the ``.[robotics]`` extra."""
    import contextlib
    import io

    try:
        import gymnasium
        # its import prints a notice about the Adroit hand envs' rewards to stderr: not about PointMaze
        with contextlib.redirect_stderr(io.StringIO()):
            import gymnasium_robotics
    except ImportError as err:
        raise ImportError(f"the PointMaze envs need gymnasium-robotics and mujoco ({err}); install them with "
                          f"`pip install -e '.[robotics]'`") from None
    from .gym_adapter import make_gym_goal_env

    gymnasium.register_envs(gymnasium_robotics)
    env_id = f"PointMaze_{maze}-v3"
    if env_id not in gymnasium.registry:
        raise ValueError(f"unknown PointMaze maze {maze!r} (no {env_id} in gymnasium-robotics)")
    # the maze's free area: map cells of size maze_size_scaling (1), centred on the origin
    probe = gymnasium.make(env_id, continuing_task=False).unwrapped
    half = torch.tensor([probe.maze.x_map_center, probe.maze.y_map_center]) - probe.maze.maze_size_scaling
    probe.close()
    return make_gym_goal_env(env_id, batch_size=batch_size, seed=seed, device=device, continuing_task=False,
                             goal_tolerance=goal_tolerance, max_episode_steps=max_steps,
                             goal_low=(-half).tolist(), goal_high=half.tolist(), **make_kwargs)


register_env("pointmaze", make_pointmaze)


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
