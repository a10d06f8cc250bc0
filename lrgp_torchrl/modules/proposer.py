"""The high agent as a goal proposer (thesis Sections 4.3.2 and 5.2).

The high hierarchy's action space is the goal space: its actions are subgoal proposals. With a
continuous learner (SAC, TD3, DDPG) the agent acts in the continuous box
``[space.continuous_low, space.continuous_high]`` (for a grid ``[0, N]`` per dimension, cells being
``[x, x + 1)``) and a proposal becomes a goal by ``space.to_point`` (floor-and-clip for grids,
thesis Section 5.2 and Appendix A); with DDQN each grid cell is one discrete action
(``Categorical(space.n_cells)``, mapped by ``space.from_index``). Hindsight subgoals go the other
way (:meth:`GoalProposer.goal_to_action`): a cell's centre for continuous learners, its index for
DDQN.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, TensorSpec

from ..envs.goal_space import Space
from .agents import CONTINUOUS_ALGORITHMS, DISCRETE_ALGORITHMS, Agent, make_agent

__all__ = ["GoalProposer", "action_spec_for", "make_high_agent"]


def action_spec_for(algorithm: str, space: Space, device="cpu") -> TensorSpec:
    """The high agent's action spec for goal space ``space``: the continuous proposal box for
    ``sac``/``td3``/``ddpg``, ``Categorical(space.n_cells)`` for ``ddqn`` (discrete spaces only)."""
    if algorithm in CONTINUOUS_ALGORITHMS:
        return Bounded(low=space.continuous_low.clone(), high=space.continuous_high.clone(), shape=(space.dim,),
                       dtype=torch.float32, device=device)
    if algorithm in DISCRETE_ALGORITHMS:
        if not space.discrete:
            raise ValueError(f"algorithm {algorithm!r} proposes grid cells and needs a discrete goal space; "
                             f"this one is continuous (use one of {list(CONTINUOUS_ALGORITHMS)})")
        return Categorical(space.n_cells, shape=(), dtype=torch.int64, device=device)
    raise ValueError(f"unknown algorithm {algorithm!r} for a goal space of dimension {space.dim}; "
                     f"choose one of {list(DISCRETE_ALGORITHMS + CONTINUOUS_ALGORITHMS)}")


class GoalProposer:
    """Adapts an :class:`~lrgp_torchrl.modules.agents.Agent` whose action space is the goal space.

    Args:
        agent: the high agent (built with :func:`action_spec_for` ``(agent.algorithm, space)``).
        space: the goal :class:`~lrgp_torchrl.envs.goal_space.Space`.
    """

    def __init__(self, agent: Agent, space: Space):
        if not isinstance(space, Space):
            raise TypeError(f"space must be a goal Space, got {type(space).__name__}")
        expected = action_spec_for(agent.algorithm, space)
        spec = agent.action_spec
        if type(spec) is not type(expected) or spec.shape != expected.shape or (
                isinstance(spec, Categorical) and spec.space.n != expected.space.n) or (
                isinstance(spec, Bounded) and not (torch.equal(spec.space.low.cpu(), expected.space.low)
                                                   and torch.equal(spec.space.high.cpu(), expected.space.high))):
            raise ValueError(f"agent {agent.name!r} acts in {spec}, but goal space proposals need {expected}")
        self.agent, self.space = agent, space
        self.algorithm = agent.algorithm
        self.discrete_actions = agent.algorithm in DISCRETE_ALGORITHMS

    def propose(self, td: TensorDictBase, explore: bool = True) -> torch.Tensor:
        """Goals ``[..., goal_dim]`` proposed for ``td``'s ``observation`` and ``desired_goal`` (the
        goal to reach); also writes the agent's raw ``action`` into ``td``."""
        action = self.agent.act(td, explore=explore).get("action")
        return self.action_to_goal(action)

    def action_to_goal(self, action: torch.Tensor) -> torch.Tensor:
        """Map agent actions to goals (``space.from_index`` for ddqn, ``space.to_point`` otherwise)."""
        if self.discrete_actions:
            return self.space.from_index(action)
        if action.shape[-1:] != (self.space.dim,):
            raise ValueError(f"expected proposals of shape [..., {self.space.dim}], got {tuple(action.shape)}")
        return self.space.to_point(action)

    def goal_to_action(self, goals: torch.Tensor) -> torch.Tensor:
        """The action the agent's loss sees for hindsight goals ``[..., goal_dim]``: the cell index
        (int64, ``[...]``) for ddqn, ``space.to_continuous(goal)`` (float32, ``[..., goal_dim]``)
        otherwise."""
        if goals.shape[-1:] != (self.space.dim,):
            raise ValueError(f"expected goals of shape [..., {self.space.dim}], got {tuple(goals.shape)}")
        space = self.space
        low, high = space.low.to(goals.device), space.high.to(goals.device)
        if space.discrete:
            if bool(((goals < low) | (goals > high) | (goals != torch.round(goals))).any()):
                raise ValueError(f"goals must be integer cells within [{space.low.tolist()}, {space.high.tolist()}]")
        if self.discrete_actions:
            return space.index(goals)
        return space.to_continuous(goals).to(torch.float32)


def make_high_agent(algorithm: str, observation_spec, goal_space: Space, *, goal_spec=None, name: str = "high",
                    **kwargs) -> tuple[Agent, GoalProposer]:
    """Build the high agent for ``goal_space`` and its :class:`GoalProposer` (thesis Section 4.3.2).

    ``goal_spec`` (the ``desired_goal`` spec, whose bounds scale the network input) defaults to the
    box ``[goal_space.low, goal_space.high]``; ``kwargs`` go to :func:`make_agent`.
    """
    device = kwargs.get("device", "cpu")
    if goal_spec is None:
        goal_spec = Bounded(low=goal_space.low.clone(), high=goal_space.high.clone(), shape=(goal_space.dim,),
                            dtype=torch.float32, device=device)
    agent = make_agent(algorithm, observation_spec, goal_spec, action_spec_for(algorithm, goal_space, device),
                       name=name, **kwargs)
    return agent, GoalProposer(agent, goal_space)
