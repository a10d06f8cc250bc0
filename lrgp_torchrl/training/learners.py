"""The learners the training loop drives: :class:`LRGPLearner` (the hierarchical collector, thesis
Algorithm 4.1, feeding the low buffer with HER and the high buffer with the transition expansion and
penalties) and :class:`FlatLearner` (the flat baselines DDQN, DDQN+HER, SAC, SAC+HER of thesis
Section 5.3, on TorchRL's stock :class:`~torchrl.collectors.Collector`), and :func:`evaluate_flat`.
Both evaluate on a separate env instance with its own seed, deterministic policies and epsilon 0.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from ..collectors import HierarchicalCollector
from ..data.high_level import HighLevelTransitionsTransform
from ..data.storage import has_own_generator, sample_batches
from . import builders
from .checkpoint import buffer_state_dict, load_buffer_state_dict

__all__ = ["LRGPLearner", "FlatLearner", "evaluate_flat"]


class _Learner:
    """What the loop needs from an algorithm."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.schedule = builders.build_schedule(cfg)
        # read once: a DictConfig read resolves its interpolations every time (1.2% of a FourRooms
        # run when read at every update; docs/speed.md)
        self.low_updates = int(cfg.agent.low.updates_per_episode)
        self.low = None
        self.low_buffer = None
        #: gradient updates done (both levels)
        self.updates = 0

    def set_episode(self, episode: int):
        eps = self.schedule(episode)
        self.low.set_epsilon(eps)
        return eps

    def _update(self, agent, buffer, n: int):
        losses = None
        if buffer is None or len(buffer) < buffer.batch_size:
            return None
        if agent.update_draws_random and not has_own_generator(buffer):
            # its updates draw from the generator the sampler uses: one batch before each update
            batches = (buffer.sample() for _ in range(n))
        else:  # the same batches, drawn at once (docs/speed.md, "Replay batches drawn at once")
            batches = sample_batches(buffer, n)
        for batch in batches:
            losses = agent.update(batch)
        self.updates += n
        return losses

    def sizes(self) -> dict:
        return {"low_buffer": len(self.low_buffer)}


class LRGPLearner(_Learner):
    """LRGP: the hierarchical collector feeding the low buffer (with HER) and the high buffer
    (transition expansion and penalties)."""

    def __init__(self, cfg, seed: int):
        super().__init__(cfg)
        lrgp = cfg.lrgp
        self.high_updates = int(cfg.agent.high.updates_per_episode)
        self.reachability_updates = int(lrgp.reachability_updates)
        self.env = builders.build_env(cfg, cfg.train.num_envs, seed)
        self.eval_env = builders.build_env(cfg, cfg.eval.episodes, seed + cfg.eval.seed_offset)
        self.low = builders.build_low_agent(cfg, self.env)
        self.high, self.proposer = builders.build_high_agent(cfg, self.env)
        self.her = builders.build_her(cfg, self.env, seed + 1)
        # HER on it: the collector finds it there
        self.low_buffer = builders.build_low_buffer(cfg, self.her, seed=seed + 4)
        self.high_buffer = builders.build_buffer(cfg.agent.high, cfg.device, seed=seed + 5,
                                                 transform=HighLevelTransitionsTransform(
            lrgp.estimator, lrgp.one_run_pairs, goal_to_action=self.proposer.goal_to_action,
            next_run_subgoals=lrgp.next_run_subgoals))
        self.reachability = builders.build_reachability(cfg, self.env)
        self.visited = builders.build_visited_goals(cfg, self.env)
        common = dict(low_horizon=lrgp.low_horizon, high_horizon=lrgp.high_horizon, run_limit=lrgp.run_limit,
                      penalty=lrgp.penalty)
        self.collector = HierarchicalCollector(
            self.env, self.proposer, self.low, self.reachability, self.visited, train=True,
            low_buffer=self.low_buffer, high_buffer=self.high_buffer, seed=seed + 2, **common)
        self.eval_collector = HierarchicalCollector(
            self.eval_env, self.proposer, self.low, self.reachability, self.visited, train=False,
            reset_finished=False, seed=seed + 3, test_retry=lrgp.test_retry,
            retry_noise=lrgp.retry_noise, **common)

    def set_episode(self, episode: int):
        """The epsilon of Figure A.1 for this episode: the low agent's exploration, a DDQN high
        agent's (Table A.3's epsilon-greedy holds for every DDQN), and the collector's
        epsilon-greedy reachability and visited-goal answers."""
        eps = super().set_episode(episode)
        self.high.set_epsilon(eps)
        self.collector.epsilon = eps
        return eps

    def episodes(self):
        return iter(self.collector)

    @property
    def env_steps(self) -> int:
        return self.collector.env_steps

    def update(self, n_episodes: int) -> dict:
        out = {}
        low = self._update(self.low, self.low_buffer, n_episodes * self.low_updates)
        high = self._update(self.high, self.high_buffer, n_episodes * self.high_updates)
        if self.reachability.learns_from_negatives:  # a learned classifier (lrgp.reachability=mlp)
            self.reachability.update(n_batches=n_episodes * self.reachability_updates)
        for prefix, losses in (("low", low), ("high", high)):
            if losses is not None:
                out.update({f"{prefix}/{k}": v for k, v in losses.items()})
        return out

    def evaluate(self):
        return self.eval_collector.rollout_episodes()

    def sizes(self) -> dict:
        return {"low_buffer": len(self.low_buffer), "high_buffer": len(self.high_buffer),
                "reachable_size": len(self.reachability),
                "allowed_size": len(self.visited) if self.visited is not None else None}

    def state_dict(self) -> dict:
        return {"low": self.low.state_dict(), "high": self.high.state_dict(),
                "low_buffer": buffer_state_dict(self.low_buffer), "high_buffer": buffer_state_dict(self.high_buffer),
                "reachability": self.reachability.state_dict(),
                "visited": self.visited.state_dict() if self.visited is not None else None,
                "collector": self.collector.state_dict(), "eval_collector": self.eval_collector.state_dict()}

    def load_policy_state(self, state: dict):
        """What acting needs from a checkpoint (evaluation): both agents, the reachability table
        and the visited-goal history."""
        self.low.load_state_dict(state["low"])
        self.high.load_state_dict(state["high"])
        self.reachability.load_state_dict(state["reachability"])
        if self.visited is not None:
            self.visited.load_state_dict(state["visited"])

    def load_state_dict(self, state: dict):
        self.load_policy_state(state)
        low_buffer = state["low_buffer"]
        if self.her is not None and "her" in state["collector"]:
            # a checkpoint from before HER's state moved onto the low buffer (its HERTransform): the
            # buffer's state has no transform state, the collector's "her" entry has HER's
            low_buffer = {**low_buffer, "_transforms": self.low_buffer.transform.state_dict()}
        load_buffer_state_dict(self.low_buffer, low_buffer)  # HER's pending episodes with it
        load_buffer_state_dict(self.high_buffer, state["high_buffer"])
        self.collector.load_state_dict(state["collector"])  # after the buffers (it may drop HER's pending steps)
        self.eval_collector.load_state_dict(state["eval_collector"])


def evaluate_flat(env, agent, explore: bool = False) -> TensorDict:
    """One episode in each of the B envs with the greedy policy (with ``explore``, the training
    policy: sampled / epsilon-greedy actions, a diagnostic); returns per-episode ``success`` and
    ``steps`` (the time-limit is the only failure mode of a flat agent)."""
    B = env.batch_size[0]
    td = env.reset()
    alive = torch.ones(B, dtype=torch.bool, device=env.device)
    success = torch.zeros_like(alive)
    steps = torch.zeros(B, dtype=torch.long, device=env.device)
    for _ in range(env.max_episode_steps):
        td = agent.act(td, explore=explore)
        nxt = env.step(td)["next"]
        steps += alive.long()
        success |= alive & nxt["terminated"].squeeze(-1)
        alive &= ~nxt["done"].squeeze(-1)
        if not bool(alive.any()):
            break
        td = nxt.select("observation", "achieved_goal", "desired_goal")
    return TensorDict(success=success, steps=steps, batch_size=[B])


class FlatLearner(_Learner):
    """A flat goal-conditioned agent (agent.low) on TorchRL's stock Collector, with or without
    HER (thesis Section 5.3)."""

    def __init__(self, cfg, seed: int):
        super().__init__(cfg)
        self.env = builders.build_env(cfg, cfg.train.num_envs, seed)
        self.eval_env = builders.build_env(cfg, cfg.eval.episodes, seed + cfg.eval.seed_offset)
        self.low = builders.build_low_agent(cfg, self.env)
        self.her = builders.build_her(cfg, self.env, seed + 1)
        # with HER, it relabels what it is given
        self.low_buffer = builders.build_low_buffer(cfg, self.her, seed=seed + 4)
        B = self.env.batch_size[0]
        # the policy is a plain goal-conditioned actor: it needs no env transform (InitTracker, ...)
        self.collector = Collector(self.env, _ExplorationPolicy(self.low), frames_per_batch=B, total_frames=-1,
                                   device=cfg.device, auto_register_policy_transforms=False)
        self.collector.set_seed(seed + 2)
        self._env_steps = 0

    def episodes(self):
        """Yield the number of training episodes that ended, after writing the collected steps."""
        for batch in self.collector:
            self._env_steps += batch.numel()
            ended = int(batch["next", "done"].sum())
            # [B, T] steps with HER (it needs each env's episodes), else flat [B * T] transitions
            self.low_buffer.extend(batch.exclude("collector") if self.her is not None
                                   else batch.reshape(-1).exclude("collector"))
            if ended:
                yield TensorDict(success=batch["next", "terminated"].reshape(-1)[batch["next", "done"].reshape(-1)],
                                 batch_size=[ended])

    @property
    def env_steps(self) -> int:
        return self._env_steps

    def update(self, n_episodes: int) -> dict:
        losses = self._update(self.low, self.low_buffer, n_episodes * self.low_updates)
        return {} if losses is None else {f"low/{k}": v for k, v in losses.items()}

    def evaluate(self):
        return evaluate_flat(self.eval_env, self.low)

    def state_dict(self) -> dict:
        """Everything to continue exactly where it stopped: the agent, the buffer (with HER's
        pending episodes, its HERTransform's state), both envs' state and RNG, and the stock
        collector's counters and its carrier (the observations the next step acts on: the
        collector has already reset the envs whose episode ended, so the env state alone does not
        say what the policy sees next)."""
        return {"low": self.low.state_dict(), "low_buffer": buffer_state_dict(self.low_buffer),
                "env_steps": self._env_steps, "env": self.env.env_state(),
                "eval_env": self.eval_env.env_state(),
                "collector": {k: v for k, v in self.collector.state_dict().items()
                              if k in ("frames", "iter", "traj_pool")},
                "carrier": self.collector._carrier.to_dict()}

    def load_policy_state(self, state: dict):
        """What acting needs from a checkpoint (evaluation): the agent."""
        self.low.load_state_dict(state["low"])

    def load_state_dict(self, state: dict):
        self.load_policy_state(state)
        load_buffer_state_dict(self.low_buffer, state["low_buffer"])  # HERTransform's state with it
        # an env that cannot restore its episodes in progress (a wrapped gymnasium env) continues
        # from the fresh reset the collector made when it was built: HER's pending steps of the old
        # episodes and the old carrier are dropped
        restores = self.env.restores_episodes
        if self.her is not None:
            if restores and state.get("her") is not None:  # checkpoints before HER's state was the buffer's only
                self.her.load_state_dict(state["her"])
            if not restores:
                self.her.drop_pending()
        self._env_steps = state["env_steps"]
        self.env.load_env_state(state["env"])
        self.eval_env.load_env_state(state["eval_env"])
        c = self.collector
        # frames, iter and the trajectory pool through the public API (strict=False: the env and
        # the policy are restored above); it then starts fresh trajectories in its carrier
        c.load_state_dict(state["collector"], strict=False)
        if not restores:
            return
        # the carrier (the observations the next step acts on) is a private attribute, on purpose: no
        # public API restores it, and without it a resumed run would not continue the episodes in
        # progress exactly (tests/test_train.py checks it does)
        c._carrier.update(TensorDict(state["carrier"], batch_size=c._carrier.batch_size, device=c._carrier.device))


class _ExplorationPolicy(torch.nn.Module):
    """The agent's exploration policy as a module a stock Collector can call."""

    def __init__(self, agent):
        super().__init__()
        self.agent = agent

    def forward(self, td):
        return self.agent.act(td, explore=True)
