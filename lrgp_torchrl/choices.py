"""Every set of named choices, in one place, used both by the config schema's validation
(:mod:`lrgp_torchrl.config`) and by the code that acts on them (the agents, HER, the high-level
expansion, the collector, the built-in envs).

This module imports nothing heavy (no torch), so that a bad config is refused before torch loads.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PROGRAM_ALGORITHMS", "AGENT_ALGORITHMS", "DISCRETE_ACTION_AGENTS", "CONTINUOUS_ACTION_AGENTS",
           "LOW_AGENT_CHOICES", "HER_STRATEGIES", "ESTIMATORS", "REACHABILITY", "RUN_LIMITS", "TEST_RETRY_RULES",
           "RETRY_NOISE", "UPDATE_PATHS", "LOGGER_BACKENDS", "PROGRESS_MODES", "EXPLORATION_SCHEDULES", "BUILTIN_ENVS", "EnvFacts"]

#: what ``python train.py`` trains: LRGP (thesis Chapter 4) or a flat baseline (Section 5.3)
PROGRAM_ALGORITHMS = ("lrgp", "ddqn", "ddqn_her", "sac", "sac_her")
#: base learners of one hierarchy (:func:`lrgp_torchrl.modules.make_agent`)
DISCRETE_ACTION_AGENTS = ("ddqn",)
CONTINUOUS_ACTION_AGENTS = ("sac", "td3", "ddpg")
AGENT_ALGORITHMS = DISCRETE_ACTION_AGENTS + CONTINUOUS_ACTION_AGENTS
#: the files of the agent.low config group (conf/agent.low/)
LOW_AGENT_CHOICES = ("ddqn", "sac")
#: HER goal-selection strategies (Andrychowicz et al. 2017; thesis Algorithm 2.4 uses "future")
HER_STRATEGIES = ("future", "final", "episode")
#: high-level value targets (thesis Section 4.3.2)
ESTIMATORS = ("monte_carlo", "bellman")
#: reachability functions (thesis Section 4.3.3)
REACHABILITY = ("table", "mlp")
#: when a low-level run ends: Hl actions (thesis) or Hl forward moves within 2 Hl actions (author, MiniGrid)
RUN_LIMITS = ("actions", "forward")
#: evaluation: which penalised proposals make the next one a retry (Section 4.3.4), or "direct": push
#: only proposals the reachability function vouches for, else the low level pursues the top goal
TEST_RETRY_RULES = ("not_allowed", "penalised", "direct")
#: evaluation: how a retried proposal is drawn
RETRY_NOISE = ("uniform", "policy")
#: how an agent's update is computed (:func:`lrgp_torchrl.modules.make_agent`): "fused" (DDQN/SAC
#: arithmetic of lrgp_torchrl.modules.fused, fused AdamW, one foreach soft update; other algorithms
#: get "lean"), "lean" (the stock TorchRL loss module, fused AdamW, one foreach soft update) or
#: "stock" (the stock loss, AdamW and SoftUpdate.step as TorchRL ships them)
UPDATE_PATHS = ("fused", "lean", "stock")
LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
PROGRESS_MODES = ("auto", "bar", "lines", "none")
EXPLORATION_SCHEDULES = ("exponential", "linear")


@dataclass(frozen=True)
class EnvFacts:
    """What config validation needs to know of a built-in env without building it (or importing
    torch): whether its actions and goals are discrete, whether it has a forward action (for
    ``run_limit="forward"``), whether it has a grid size, and the extra it needs.
    ``tests/test_config.py`` checks them against the built envs."""

    discrete_actions: bool
    discrete_goals: bool
    forward_action: bool
    sized: bool
    extra: str | None = None


#: the envs of conf/env (``lrgp_torchrl.envs.ENVS`` registers their factories)
BUILTIN_ENVS = {
    "minigrid_empty": EnvFacts(True, True, True, True),
    "minigrid_fourrooms": EnvFacts(True, True, True, True),
    "pendulum": EnvFacts(False, False, False, False),
    "pointmaze": EnvFacts(False, False, False, False, extra="robotics"),
}
