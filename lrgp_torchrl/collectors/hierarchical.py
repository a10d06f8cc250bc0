"""The hierarchical collector of LRGP (thesis Algorithm 4.1; docs/design.md, "Data flow").

B episodes run in parallel on one batched goal env. Each tick, vectorised over the B envs:

1. **Decide.** Every live env without a run in progress asks the reachability function whether
   the top of its goal stack is reachable from its state (Section 4.3.3). Envs whose top goal is
   not: the high agent proposes a subgoal (one batched forward); bad proposals (equal to the top
   goal, already achieved by the state, or never visited: Section 4.3.2 "Special Cases" and 4.3.4)
   become penalty transitions and are not pushed, good ones are pushed. This repeats until every
   env has a reachable top goal or has used its Hh proposals. A proposal never steps the env.
2. **Act.** Every live env takes one low-level step towards its top goal (one batched forward,
   one batched ``env.step``). The low transition carries the subgoal as its goal, with reward and
   ``terminated`` recomputed for it (Section 4.3.1).
3. **Bookkeep.** A run ends on reaching its subgoal, on the run limit (Hl actions, or Hl forward
   moves within 2 Hl actions: ``run_limit="forward"``, the author's rule for MiniGrid), or on the
   env's time limit; its positive state-goal pairs go to the reachability table, its end state to
   the episode's run endpoints, and every goal it achieves is popped. An episode ends on an empty
   stack (success), after more than Hh proposals, on the env's time limit, or when the env
   terminates (a success if the episode's goal was reached on the way to a subgoal; the author's
   code ignores the env's end and walks on to the subgoal instead); its run endpoints
   are expanded into high-level transitions (Section 4.3.2), its low transitions relabelled by
   HER, and the env is reset in place.

The collector knows the agents only through TensorDict modules (``low.act(td, explore)`` and
``high.propose(td, explore)`` / ``high.goal_to_action``). It yields, per batch, a TensorDict of
the statistics of the episodes that finished (success, proposals, steps, runs, ...).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Callable, Iterator, NamedTuple, Protocol

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import BaseCollector
from torchrl.data import ReplayBuffer

from ..choices import RETRY_NOISE, RUN_LIMITS, TEST_RETRY_RULES
from ..data.her import HERTransform
from ..data.high_level import HighLevelTransitionsTransform, penalty_transitions
from ..data.reachability import Reachability, run_reachable_pairs
from ..data.visited_goals import VisitedGoals
from ..envs.base import GoalEnv
from ..utils.timing import PhaseTimer
from .episode_state import EpisodeState
from .goal_stack import GoalStack

__all__ = ["HierarchicalCollector", "EPISODE_STATS", "GoalProposing", "Acting"]

#: per-episode statistics the collector yields (one row per finished episode)
EPISODE_STATS = ("success", "proposals", "steps", "runs", "run_successes", "max_proposals", "stuck", "time_limit")


class GoalProposing(Protocol):
    """What the collector uses of the high level (:class:`~lrgp_torchrl.modules.GoalProposer`):
    proposals for a TensorDict of ``observation`` and ``desired_goal`` (``explore``: the
    exploration policy), and the agent's action for a goal (what the high buffer stores)."""

    def propose(self, td: TensorDictBase, explore: bool = True) -> torch.Tensor: ...

    def goal_to_action(self, goals: torch.Tensor) -> torch.Tensor: ...


class Acting(Protocol):
    """What the collector uses of the low level (:class:`~lrgp_torchrl.modules.Agent`): a
    TensorDict of ``observation`` and ``desired_goal`` in, the same with ``"action"`` out."""

    def act(self, td: TensorDictBase, explore: bool = True) -> TensorDictBase: ...


class _Step(NamedTuple):
    """One tick's low-level step of the B envs (what the bookkeeping reads)."""

    acting: torch.Tensor      # envs that acted (an episode and a run in progress)
    top: torch.Tensor         # the goal each env pursued
    obs: torch.Tensor
    ag: torch.Tensor
    action: torch.Tensor
    next: TensorDictBase      # the env's answer: observation, achieved_goal, desired_goal, terminated, truncated
    next_obs: torch.Tensor    # its entries that the bookkeeping reads, looked up once
    next_ag: torch.Tensor
    reached: torch.Tensor     # acting envs whose next state achieves their top goal


def _find_transform(buffer, kind: type):
    """The first ``kind`` among a replay buffer's transforms (``ReplayBuffer.transform``, a
    ``Compose``), or None."""
    transform = getattr(buffer, "transform", None)
    if transform is None:
        return None
    for t in (transform if hasattr(transform, "__iter__") else [transform]):
        if isinstance(t, kind):
            return t
    return None


class HierarchicalCollector(BaseCollector):
    """Collects LRGP episodes on a batched goal env (see the module docstring).

    Args:
        env: a batched :class:`~lrgp_torchrl.envs.GoalEnv` (``batch_size=[B]``).
        high: the goal proposer (``propose(td, explore) -> goals``, ``goal_to_action(goals)``).
        low: the low agent (``act(td, explore) -> td`` writing ``"action"``).
        reachability: a :class:`~lrgp_torchrl.data.reachability.Reachability` (``query``, ``add``;
            ``add_negative`` where it ``learns_from_negatives``).
        visited_goals: the visited-goal history (Section 4.3.4), or None to switch it off.
        low_horizon: Hl. high_horizon: Hh.
        run_limit: ``"actions"`` (a run is at most Hl actions, the thesis) or ``"forward"`` (at
            most Hl forward moves and 2 Hl actions, the author's MiniGrid rule).
        train: training mode (explore, write buffers and tables) or evaluation mode (deterministic
            policies, epsilon 0, no writes; a penalised proposal is retried with noise, see
            ``test_retry``; a run that ends where it started fails the episode).
        low_buffer: replay buffer (``extend``) of the low transitions, or None. If it carries a
            :class:`~lrgp_torchrl.data.HERTransform`, the low level learns with HER (thesis
            Section 4.3.1, the "future" strategy by default): each finished episode's transitions are written with their
            hindsight copies; without one, low transitions are written as they are, every step.
        high_buffer: replay buffer of the high transitions, or None: it must carry a
            :class:`~lrgp_torchrl.data.HighLevelTransitionsTransform` (the expansion of Section
            4.3.2 and its estimator live there), which the collector extends with each finished
            episode's run endpoints (padded ``[E, L]`` with a ``"mask"``) and with the penalty
            transitions; a transform without ``goal_to_action`` gets ``high.goal_to_action``.
        penalty: reward of penalised proposals; default ``-(Hh + 1)`` (thesis).
        test_retry: evaluation only: which penalised proposals make the next one noisy (Section
            4.3.4: "a new one is drawn using some noise to avoid repetition"): ``"not_allowed"``
            (never-visited goals only, the thesis's text and the author's code) or ``"penalised"``
            (also a proposal equal to the top goal or already achieved, which a deterministic
            policy would otherwise repeat until Hh runs out), or ``"direct"``: a proposal is pushed
            only if it is not penalised and the reachability function says it is reachable from the
            current state (one run away); for any other proposal the low level pursues the top goal
            itself in a run (docs/results.md, "Goal Pendulum": there the greedy high level's
            unreachable proposals recurse until Hh runs out, while the low level reaches the goal).
        retry_noise: evaluation only: how the retried proposal is drawn: ``"uniform"`` (the
            author's noise around the greedy proposal: a cell in {-1, 0, 1} per dimension, or one
            tolerance on continuous spaces) or ``"policy"`` (a proposal of the high agent's
            exploration policy: SAC's own sample, TD3/DDPG's noisy action).
        episodes_per_batch: the iterator yields once at least this many episodes finished.
        total_episodes: stop after this many episodes (-1: never).
        reset_finished: reset finished envs in place (training); False runs each env once.
        seed: seed of the collector's own generator (epsilon decisions and test noise).
    """

    def __init__(
        self,
        env: GoalEnv,
        high: GoalProposing,
        low: Acting,
        reachability: Reachability,
        visited_goals: VisitedGoals | None = None,
        *,
        low_horizon: int,
        high_horizon: int,
        run_limit: str = "actions",
        train: bool = True,
        low_buffer: ReplayBuffer | None = None,
        high_buffer: ReplayBuffer | None = None,
        penalty: float | None = None,
        test_retry: str = "not_allowed",
        retry_noise: str = "uniform",
        episodes_per_batch: int = 1,
        total_episodes: int = -1,
        reset_finished: bool = True,
        seed: int | None = None,
    ):
        super().__init__()
        if env.batch_dims != 1:
            raise ValueError(f"HierarchicalCollector needs an env with batch_size [B], got {tuple(env.batch_size)}")
        if low_horizon < 1 or high_horizon < 1:
            raise ValueError(f"horizons must be >= 1, got low_horizon={low_horizon}, high_horizon={high_horizon}")
        if run_limit not in RUN_LIMITS:
            raise ValueError(f"run_limit must be one of {RUN_LIMITS}, got {run_limit!r}")
        if test_retry not in TEST_RETRY_RULES:
            raise ValueError(f"test_retry must be one of {TEST_RETRY_RULES}, got {test_retry!r}")
        if retry_noise not in RETRY_NOISE:
            raise ValueError(f"retry_noise must be one of {RETRY_NOISE}, got {retry_noise!r}")
        if run_limit == "forward" and env.forward_action is None:
            raise ValueError(f"run_limit='forward' needs an env with a forward action; {type(env).__name__} has none")
        self.trajs_per_batch = None
        self.replay_write_mode = None
        self.env, self.high, self.low = env, high, low
        self.reachability, self.visited_goals = reachability, visited_goals
        self.low_horizon, self.high_horizon, self.run_limit = low_horizon, high_horizon, run_limit
        self.train = train
        self.low_buffer, self.high_buffer = low_buffer, high_buffer
        her = _find_transform(low_buffer, HERTransform)
        if her is not None and tuple(her.her.batch_size) != (env.batch_size[0],):
            raise ValueError(f"the low buffer's HERTransform is built for batch_size {tuple(her.her.batch_size)}; "
                             f"the env has {tuple(env.batch_size)}")
        #: HER of the low level: the low buffer's HERTransform's episode assembler, or None. The
        #: collector adds each tick's steps to it and extends the buffer with the finished episodes
        #: it returns (which the transform then writes as they are), rather than extending the
        #: buffer every tick: a tick says which envs acted (an episode may end on a proposal, with
        #: no action), and a ReplayBuffer.extend per tick would land on the B = 1 hot path
        self.her = None if her is None else her.her
        if high_buffer is not None:
            expansion = _find_transform(high_buffer, HighLevelTransitionsTransform)
            if expansion is None:
                raise ValueError("high_buffer must carry a HighLevelTransitionsTransform (the high-level transition "
                                 "expansion, Section 4.3.2): ReplayBuffer(storage=..., transform="
                                 "HighLevelTransitionsTransform(estimator, one_run_pairs))")
            if expansion.goal_to_action is None:
                expansion.goal_to_action = high.goal_to_action
        self.penalty = float(-(high_horizon + 1) if penalty is None else penalty)
        self.test_retry, self.retry_noise = test_retry, retry_noise
        self.episodes_per_batch, self.total_episodes = episodes_per_batch, total_episodes
        self.reset_finished = reset_finished
        #: epsilon of the reachability and visited-goal look-ups (the thesis's epsilon-greedy True)
        self.epsilon = 0.0
        self.device = env.device
        self.generator = torch.Generator(device=self.device)
        if seed is not None:
            self.generator.manual_seed(seed)
        self.goal_space = env.goal_space
        self.goal_achieved: Callable = env.goal_achieved
        # our goal envs step without EnvBase.step's bookkeeping; anything else (e.g. a TransformedEnv
        # around one) through its public step
        self._env_step: Callable = (env.step_next if isinstance(env, GoalEnv)
                                    else lambda td: env.step(td).get("next"))
        # reachability keys: the full state for discrete spaces, sgm(s) for continuous ones (eq. A.1)
        self._reach_key = "observation" if env.state_space.discrete else "achieved_goal"
        # evaluation's "stuck" rule: a run that did not leave its goal cell (discrete state spaces),
        # else one that returned to its exact start state (see _advance_runs)
        self._stuck_in_cell = bool(env.state_space.discrete)
        # Reachability.learns_from_negatives (lrgp_torchrl.data.reachability); minimal stand-ins may omit it
        self._uses_negatives = bool(getattr(reachability, "learns_from_negatives", False))
        self.episodes = 0
        #: low-level actions of the training episodes that ended (``env_steps`` adds those in progress)
        self._steps_done = 0
        self._td = None  # current observation tensordict of the env
        #: every live env is known to be in a run (no decision to make: _decide returns at once)
        self._all_in_runs = False
        #: time per phase (decide, act, her, expansion, reachability), when enabled (benchmarks)
        self.timer = PhaseTimer(enabled=False)

    # ------------------------------------------------------------------------------------------
    # state
    def _init_state(self):
        env, B, dev = self.env, self.env.batch_size[0], self.device
        self._steps_done += self._steps_in_progress()  # the steps of the episodes dropped stay counted
        ds = env.observation_spec["observation"].shape[-1]
        dg = env.observation_spec["desired_goal"].shape[-1]
        run_capacity = self.low_horizon if self.run_limit == "actions" else 2 * self.low_horizon
        self.stack = GoalStack(B, self.high_horizon + 1, dg, device=dev)
        #: the B episodes in progress (counters, the current runs, the run endpoints)
        self.state = EpisodeState.empty(B, ds, dg, run_capacity, env.max_episode_steps, device=dev)
        self._rows = torch.arange(B, device=dev)
        self._no_env = torch.zeros(B, dtype=torch.bool, device=dev)  # (read only: no episode ends)
        self._td = env.reset()
        self._start_episodes(torch.ones(B, dtype=torch.bool, device=dev))

    def _start_episodes(self, mask: torch.Tensor):
        self._all_in_runs = False  # new episodes start without a run
        self.stack.reset(self._td["desired_goal"], mask)
        self.state.start_episodes(mask, self._td["observation"], self._td["achieved_goal"])

    def _start_runs(self, mask: torch.Tensor):
        if bool(mask.any()):  # most proposal rounds start no run: skip the masked writes (B = 1 ticks)
            self.state.start_runs(mask, self._td["observation"], self._td["achieved_goal"])

    # ------------------------------------------------------------------------------------------
    # 1. decide
    def _decide(self) -> torch.Tensor:
        """Proposals until every live env has a reachable top goal (a run starts) or has used its
        Hh proposals (returned: ``failed``, or None if none did); penalised proposals become
        high-level transitions."""
        if self._all_in_runs:  # no run ended and no episode started since the last decision
            return None
        s, td = self.state, self._td
        eps = self.epsilon if self.train else 0.0
        penalties = []
        failed = None
        need = s.alive & ~s.in_run  # live envs without a run; each round some start one or fail
        for _ in range(self.high_horizon + 2):
            if not bool(need.any()):
                self._all_in_runs = True  # (or failed: their episodes end in this tick)
                break
            top = self.stack.top()
            reachable = self.reachability.query(td[self._reach_key], top, epsilon=eps, generator=self.generator)
            self._start_runs(need & reachable)
            ask = need & ~reachable
            if not bool(ask.any()):
                self._all_in_runs = True
                break
            s.proposals = s.proposals + ask.long()
            over = ask & (s.proposals > self.high_horizon)
            failed = over if failed is None else failed | over
            ask = ask & ~over
            need = ask  # the envs that ask again next round (about their new top goal, or after a penalty)
            if not bool(ask.any()):
                continue
            obs, ag = td["observation"], td["achieved_goal"]
            high_td = TensorDict(observation=obs, desired_goal=top, batch_size=obs.shape[:1])
            goal = self.high.propose(high_td, explore=self.train)
            non_finite = ask & ~torch.isfinite(goal).all(-1)
            if bool(non_finite.any()):  # NaN would pass every penalty check unseen
                bad_goals = goal[non_finite][:3].tolist()
                raise RuntimeError(f"the high level proposed a non-finite goal (e.g. {bad_goals}): its network "
                                   "or the observation it was given holds NaN or inf")
            if not self.train and self.retry_noise == "uniform":
                goal = torch.where(s.noise.unsqueeze(-1), self._noisy(goal), goal)
            elif not self.train and bool((ask & s.noise).any()):
                goal = torch.where(s.noise.unsqueeze(-1), self.high.propose(high_td, explore=True), goal)
            same_as_top = self.goal_achieved(goal, top)
            achieved_now = self.goal_achieved(ag, goal)
            allowed = (self.visited_goals.query(goal, epsilon=eps, generator=self.generator)
                       if self.visited_goals is not None else torch.ones_like(ask))
            bad = ask & (same_as_top | achieved_now | ~allowed)
            push = ask & ~bad
            if not self.train and self.test_retry == "direct":
                # push only a subgoal the reachability function vouches for (one run away); for any
                # other proposal the low level pursues the top goal itself
                vouched = self.reachability.query(td[self._reach_key], goal, epsilon=0.0, generator=self.generator)
                push = push & vouched
                self._start_runs(ask & ~push)
                need = push
            elif not self.train:
                s.noise = torch.where(ask, bad if self.test_retry == "penalised" else ~allowed, s.noise)
            if self.train and self.high_buffer is not None and bool(bad.any()):
                penalties.append((obs[bad], goal[bad], top[bad]))
            if bool(push.any()):
                self.stack.push(goal, push)
        if penalties:  # one TensorDict for the tick's penalised proposals, in the order they were made
            obs_p, goal_p, top_p = (torch.cat(x) for x in zip(*penalties))
            self.high_buffer.extend(penalty_transitions(obs_p, goal_p, top_p, self.penalty))
        return failed

    def _noisy(self, goal):
        """Evaluation-time retry of a not-allowed proposal (the author's integer noise in {-1, 0, 1}
        per dimension; for continuous spaces uniform noise of one tolerance)."""
        sp = self.goal_space
        if sp.discrete:
            noise = torch.randint(-1, 2, goal.shape, generator=self.generator, device=goal.device).float()
        else:
            noise = (torch.rand(goal.shape, generator=self.generator, device=goal.device) * 2 - 1) * sp.tolerance
        return sp.to_point(goal + noise)

    # ------------------------------------------------------------------------------------------
    # 2. act
    def _act(self, acting: torch.Tensor) -> _Step:
        """One low-level action of every env towards its top goal (one batched forward and one
        batched env step; envs not ``acting`` step too, and their step is ignored)."""
        td, top = self._td, self.stack.top()
        obs, ag = td["observation"], td["achieved_goal"]
        B = obs.shape[0]
        with self.timer("act"):
            low_td = self.low.act(TensorDict(observation=obs, desired_goal=top, batch_size=[B]), explore=self.train)
            action = low_td["action"]
            nxt = self._env_step(TensorDict(action=action, batch_size=[B], device=self.device))
        next_ag = nxt["achieved_goal"]
        reached = self.goal_achieved(next_ag, top) & acting
        return _Step(acting, top, obs, ag, action, nxt, nxt["observation"], next_ag, reached)

    # ------------------------------------------------------------------------------------------
    # 3. bookkeep
    def _tick(self) -> TensorDictBase | None:
        """Decide, act and bookkeep once (module docstring); the statistics of the episodes that
        ended in this tick, or None."""
        s = self.state
        with self.timer("decide"):
            failed = self._decide()
        step = self._act(s.alive & s.in_run)  # (no failed env is in a run: it failed asking for one)
        acting, nxt = step.acting, step.next
        env_ended = nxt["done"].squeeze(-1) & acting
        run_ended, stuck = self._advance_runs(step, env_ended)
        if self.train and self.visited_goals is not None:
            self.visited_goals.add(step.next_ag, check=False, mask=acting)

        # An episode ends on success, on its env's end, stuck, or failed. The first three happen
        # only in a tick in which a run ends: goals are popped (and a stack empties) only when a
        # run ends, and an env's end ends its run. Most ticks end no run and fail no env: they
        # skip the flags below and their host reads.
        success = None
        if run_ended:
            # success: an empty stack, or the env ending the episode on its own goal, reached in
            # passing during a run towards a subgoal (an env that terminates for another reason,
            # e.g. a third-party env's failure state, ends the episode as a failure)
            env_terminated = nxt["terminated"].squeeze(-1) & acting
            if bool(env_terminated.any()):
                reached_final = self.goal_achieved(step.next_ag, nxt["desired_goal"])
                success = acting & ((self.stack.depth == 0) | (env_terminated & reached_final))
            else:
                success = acting & (self.stack.depth == 0)
            ended = success | env_ended
            for flags in (failed, stuck):  # (failed envs are live ones: _decide); None: no env
                if flags is not None:
                    ended = ended | flags
        else:
            ended = failed
        any_ended = ended is not None and bool(ended.any())
        if ended is None:
            ended = self._no_env
        if self.train:
            with self.timer("her"):
                # (the env's truncated flag as it is: the rows of envs that did not act are not kept)
                self._write_low(self._low_transition(step, nxt["truncated"]), acting, ended, any_ended)
        # the next observation, from the entries already at hand (one select costs more at B = 1)
        self._td = TensorDict._new_unsafe(dict(observation=step.next_obs, achieved_goal=step.next_ag,
                                               desired_goal=nxt["desired_goal"]), batch_size=nxt.batch_size,
                                          device=nxt.device)
        if not any_ended:
            return None
        env_truncated = nxt["truncated"].squeeze(-1) & acting
        return self._end_episodes(ended, success, failed, stuck, env_truncated)

    def _advance_runs(self, step: _Step, env_ended: torch.Tensor) -> tuple[bool, torch.Tensor | None]:
        """Record the step in each run; end the runs that reached their goal, hit the run limit or
        the env's end: their reachable pairs, endpoints and pops. Returns whether any run ended,
        and the evaluation envs whose run ended where it started (``stuck``: the episode fails), or
        None where none can be (no run ended, or training)."""
        s, acting = self.state, step.acting
        next_obs, next_ag = step.next_obs, step.next_ag
        forward = step.action == self.env.forward_action if self.run_limit == "forward" else None
        s.record_step(acting, self._rows, next_obs, next_ag, forward)
        if self.run_limit == "forward":
            limit = (s.run_forward >= self.low_horizon) | (s.run_len >= 2 * self.low_horizon)
        else:
            limit = s.run_len >= self.low_horizon
        run_end = acting & (step.reached | limit | env_ended)
        if not bool(run_end.any()):
            return False, None
        self._all_in_runs = False  # the next decision has envs to ask for
        # a run "moved" if its end state's goal differs from its start's. Runs that did not (on MiniGrid,
        # turns only) are not kept as endpoints, unlike the author's code, which keeps any change of
        # the full state: such an endpoint would teach the high level that proposing its own cell
        # costs one run, where the collector penalises that proposal as already achieved
        moved = ~self.goal_achieved(s.run_ag[:, 0], next_ag)
        s.end_runs(run_end, step.reached, run_end & moved, self._rows, next_obs, next_ag)
        if self.train:
            with self.timer("reachability"):
                # a negative is a run that used its whole horizon Hl and missed (Section 4.3.3),
                # not one cut short by the env's time limit or termination
                self._learn_reachability(run_end, run_end & ~step.reached & limit, step.top)
        self.stack.pop_achieved(next_ag, self.goal_achieved, run_end)
        stuck = None
        if not self.train:
            # a deterministic policy in a deterministic env repeats a run that ends where it
            # started, so the episode fails (the author's rule). On a discrete state space that
            # is a run that did not leave its cell; on a continuous one only an exact return to the
            # start state (a run that ends within tolerance of its start has still moved the state:
            # on PointMaze the tolerance rule ended 92% of test episodes, docs/results.md). With
            # tolerances the end state can also be within tolerance of both the start and the
            # subgoal: a run that reached its subgoal is never "stuck"
            if self._stuck_in_cell:
                returned = ~moved
            else:
                returned = (s.run_obs[:, 0] == next_obs).all(-1)
            stuck = run_end & returned & ~step.reached
        return True, stuck

    def _low_transition(self, step: _Step, truncated: torch.Tensor) -> dict:
        """The low level's transition of this tick, as its leaves (the entries of a transition
        TensorDict, nested keys as tuples; HER appends them without a TensorDict, see
        :meth:`~lrgp_torchrl.data.HindsightExperienceReplay.add_step`): its goal is the subgoal
        it pursued, with reward -1/0 and ``terminated`` recomputed for it (Section 4.3.1);
        ``truncated``: the env's flags, ``[B, 1]``."""
        reached = step.reached.unsqueeze(-1)
        return {
            "observation": step.obs, "achieved_goal": step.ag, "desired_goal": step.top, "action": step.action,
            ("next", "observation"): step.next_obs, ("next", "achieved_goal"): step.next_ag,
            ("next", "desired_goal"): step.top, ("next", "reward"): torch.where(reached, 0.0, -1.0),
            ("next", "terminated"): reached, ("next", "truncated"): truncated, ("next", "done"): reached | truncated,
        }

    def _end_episodes(self, ended, success, failed, stuck, env_truncated) -> TensorDictBase:
        """Statistics of the episodes in ``ended``, their high-level expansion, and (training) a
        reset of their envs in place (``success``, ``failed`` or ``stuck`` None: no env is)."""
        s = self.state
        success = torch.zeros_like(ended) if success is None else success
        failed = torch.zeros_like(ended) if failed is None else failed
        stuck = torch.zeros_like(ended) if stuck is None else stuck
        stats = TensorDict(
            # goal proposals made (at most Hh: the (Hh+1)-th "not reachable" answer ends the episode
            # without one), as the author logs them and thesis Figure 5.8a counts them
            success=success[ended], proposals=s.proposals[ended].clamp(max=self.high_horizon), steps=s.steps[ended],
            runs=s.runs[ended], run_successes=s.run_successes[ended],
            max_proposals=failed[ended] & ~success[ended], stuck=stuck[ended] & ~success[ended],
            time_limit=env_truncated[ended] & ~success[ended], batch_size=[int(ended.sum())],
        )
        if self.train:
            self._steps_done += int(stats["steps"].sum())
            with self.timer("expansion"):
                self._expand_high(ended)
        self.episodes += stats.shape[0]
        s.alive = s.alive & ~ended
        if self.reset_finished:
            # a partial reset returns the new episodes' first observations where ``_reset`` is set
            # and takes the other envs' entries from its input (EnvBase.reset fills entries missing
            # from the input with zeros): pass the current observations, so that the envs still in
            # an episode keep theirs (a copy: the reset writes into its input)
            reset_in = self._td.clone().set("_reset", ended.unsqueeze(-1))
            self._td = self.env.reset(reset_in).select("observation", "achieved_goal", "desired_goal")
            self._start_episodes(ended)
        return stats

    def _learn_reachability(self, run_end, run_failed, top):
        """Positive pairs of every run that ended (Section 4.3.3, Figure 4.2); the (start, goal)
        of runs that missed their goal are negatives, which only a learned classifier uses."""
        s = self.state
        runs = s.run_obs if self._reach_key == "observation" else s.run_ag
        states, goals = run_reachable_pairs(runs[run_end], s.run_ag[run_end], s.run_len[run_end])
        self.reachability.add(states, goals)
        if self._uses_negatives and bool(run_failed.any()):
            self.reachability.add_negative(runs[:, 0][run_failed], top[run_failed])

    def _write_low(self, low_step: dict, acting, ended, any_ended: bool):
        if self.low_buffer is None:
            return
        if self.her is not None:
            out = self.her.add_step(low_step, episode_end=ended, valid=acting, any_end=any_ended)
        else:
            out = TensorDict(low_step, batch_size=acting.shape, device=self.device)[acting]
        if out.batch_size[0]:
            self.low_buffer.extend(out)  # HERTransform writes HER's output (it has "relabelled") as it is

    def _expand_high(self, ended):
        if self.high_buffer is None:
            return
        s = self.state
        n_ended, length = int(ended.sum()), s.end_obs.shape[1]
        # endpoints 0..n of each finished episode: a prefix mask, as HighLevelTransitionsTransform reads it
        mask = torch.arange(length, device=self.device) <= s.n_endpoints[ended].unsqueeze(-1)
        self.high_buffer.extend(TensorDict(observation=s.end_obs[ended], achieved_goal=s.end_ag[ended], mask=mask,
                                           batch_size=[n_ended, length]))

    @property
    def env_steps(self) -> int:
        """Low-level actions taken in training so far (the episodes that ended and those in
        progress; 0 in evaluation mode). Counted from the episodes' step counters rather than once
        per tick (a host read each tick at B = 1)."""
        return self._steps_done + self._steps_in_progress()

    def _steps_in_progress(self) -> int:
        """Training actions of the episodes in progress (0 in evaluation mode or before the first)."""
        if self._td is None or not self.train:
            return 0
        s = self.state
        return int((s.steps * s.alive).sum())

    # ------------------------------------------------------------------------------------------
    # BaseCollector API
    def rollout_episodes(self, on_tick: Callable | None = None) -> TensorDictBase:
        """Run each of the B envs for exactly one episode (no reset of finished envs) and return
        the B episodes' statistics (evaluation).

        ``on_tick(collector, alive)``, if given, is called after the reset and after every tick
        with the mask of the envs whose episode was still running before it (e.g. to render
        ``collector.stack``)."""
        keep, self.reset_finished = self.reset_finished, False
        try:
            self._init_state()
            if on_tick is not None:
                on_tick(self, self.state.alive.clone())
            out = []
            while bool(self.state.alive.any()):
                alive = self.state.alive.clone()
                stats = self._tick()
                if stats is not None:
                    out.append(stats)
                if on_tick is not None:
                    on_tick(self, alive)
            return torch.cat(out)
        finally:
            self.reset_finished = keep

    def iterator(self) -> Iterator[TensorDictBase]:
        if self._td is None:
            self._init_state()
        pending = []
        n = 0
        while self.total_episodes < 0 or self.episodes < self.total_episodes:
            stats = self._tick()
            if stats is None:
                continue
            pending.append(stats)
            n += stats.shape[0]
            if n >= self.episodes_per_batch:
                yield torch.cat(pending)
                pending, n = [], 0
        if pending:
            yield torch.cat(pending)

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        self.generator.manual_seed(seed)
        return self.env.set_seed(seed, static_seed=static_seed)

    def state_dict(self) -> OrderedDict:
        """Everything needed to continue collecting exactly where it stopped: counters, the
        collector's generator, the envs' state and RNG, the episodes in progress (goal stacks,
        runs, endpoints). HER's pending episodes are in the low buffer's state (its HERTransform)."""
        out = OrderedDict(episodes=self.episodes, env_steps=self.env_steps, generator=self.generator.get_state(),
                          env=self.env.env_state())
        if self._td is not None:
            out.update(s=self.state.state_dict(), stack=self.stack.state_dict(),
                       td=self._td.to_dict())
        # HER's pending episodes are the low buffer's HERTransform's state: in the buffer's state_dict
        return out

    def load_state_dict(self, state_dict: OrderedDict) -> None:
        """Restore :meth:`state_dict`. On an env that cannot restore its episodes in progress
        (``env.restores_episodes`` False: a wrapped gymnasium env) the episodes in progress are
        not restored and collection starts fresh ones (HER's pending steps of the old ones are
        dropped, as they would be continued by different env states), as the flat learner does:
        load the low buffer's state first."""
        self.episodes = state_dict["episodes"]
        self.generator.set_state(state_dict["generator"])
        restores = getattr(self.env, "restores_episodes", True)
        if not restores:
            self._td = None  # the next iteration resets every env
        elif "s" in state_dict:
            if self._td is None:
                self._init_state()
            self.state.load_state_dict(state_dict["s"])
            self.stack.load_state_dict(state_dict["stack"])
            self._all_in_runs = False  # (the next tick decides anew)
            self._td = TensorDict(state_dict["td"], batch_size=self.env.batch_size, device=self.device)
        self.env.load_env_state(state_dict["env"])
        self._steps_done = state_dict["env_steps"] - self._steps_in_progress()  # those restored count on
        if self.her is not None:
            if "her" in state_dict:  # a checkpoint from before HER's state moved to the low buffer's
                self.her.load_state_dict(state_dict["her"])
            if not restores:
                self.her.drop_pending()

    def shutdown(self, timeout: float | None = None, close_env: bool = True, raise_on_error: bool = True) -> None:
        if close_env and not self.env.is_closed:
            self.env.close(raise_if_closed=False)

    def __repr__(self):
        return (f"{type(self).__name__}(B={self.env.batch_size[0]}, Hl={self.low_horizon}, Hh={self.high_horizon}, "
                f"run_limit={self.run_limit!r}, train={self.train})")
