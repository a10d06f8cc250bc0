"""The training loop: build the components, then collect, update, evaluate, checkpoint.

Two learners share the loop: :class:`LRGPLearner` (the hierarchical collector, thesis Algorithm
4.1) and :class:`FlatLearner` (the flat baselines DDQN, DDQN+HER, SAC, SAC+HER of thesis Section
5.3, on TorchRL's stock :class:`~torchrl.collectors.Collector`). Both evaluate on a separate env
instance with its own seed, deterministic policies and epsilon 0, and report the same metrics.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector

from ..collectors import HierarchicalCollector
from . import builders
from .checkpoint import (buffer_state_dict, latest_checkpoint, load_buffer_state_dict, load_checkpoint, rng_state,
                         save_atomic, set_rng_state)
from .metrics import EVAL_COLUMNS, episode_metrics
from ..utils.machine import auto_threads, describe_machine
from ..utils.timing import PhaseTimer
from .progress import Progress
from .run_files import EvalCSV, make_logger, write_summary

__all__ = ["train", "LRGPLearner", "FlatLearner", "evaluate_flat"]


class _Learner:
    """What the loop needs from an algorithm."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.schedule = builders.build_schedule(cfg)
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
        for _ in range(n):
            losses = agent.update(buffer.sample())
        self.updates += n
        return losses

    def sizes(self) -> dict:
        return {"low_buffer": len(self.low_buffer)}


class LRGPLearner(_Learner):
    """LRGP: the hierarchical collector feeding the low buffer (with HER) and the high buffer
    (transition expansion and penalties)."""

    def __init__(self, cfg, seed: int):
        super().__init__(cfg)
        lc = cfg.lrgp
        self.env = builders.build_env(cfg, cfg.train.num_envs, seed)
        self.eval_env = builders.build_env(cfg, cfg.eval.episodes, seed + cfg.eval.seed_offset)
        self.low = builders.build_low_agent(cfg, self.env)
        self.high, self.proposer = builders.build_high_agent(cfg, self.env)
        self.low_buffer = builders.build_buffer(cfg.agent.low, cfg.device)
        self.high_buffer = builders.build_buffer(cfg.agent.high, cfg.device)
        self.reachability = builders.build_reachability(cfg, self.env)
        self.visited = builders.build_visited_goals(cfg, self.env)
        self.her = builders.build_her(cfg, self.env, seed + 1)
        common = dict(low_horizon=lc.low_horizon, high_horizon=lc.high_horizon, run_limit=lc.run_limit,
                      estimator=lc.estimator, one_run_pairs=lc.one_run_pairs, penalty=lc.penalty)
        self.collector = HierarchicalCollector(
            self.env, self.proposer, self.low, self.reachability, self.visited, train=True,
            low_buffer=self.low_buffer, high_buffer=self.high_buffer, her=self.her, seed=seed + 2, **common)
        self.eval_collector = HierarchicalCollector(
            self.eval_env, self.proposer, self.low, self.reachability, self.visited, train=False,
            reset_finished=False, seed=seed + 3, test_retry=lc.test_retry,
            retry_noise=lc.retry_noise, **common)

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
        low = self._update(self.low, self.low_buffer, n_episodes * self.cfg.agent.low.updates_per_episode)
        high = self._update(self.high, self.high_buffer, n_episodes * self.cfg.agent.high.updates_per_episode)
        if hasattr(self.reachability, "update") and self.cfg.lrgp.reachability == "mlp":
            self.reachability.update(n_batches=n_episodes * self.cfg.lrgp.reachability_updates)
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
        load_buffer_state_dict(self.low_buffer, state["low_buffer"])
        load_buffer_state_dict(self.high_buffer, state["high_buffer"])
        self.collector.load_state_dict(state["collector"])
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
        self.low_buffer = builders.build_buffer(cfg.agent.low, cfg.device)
        self.her = builders.build_her(cfg, self.env, seed + 1)
        B = self.env.batch_size[0]
        # the policy is a plain goal-conditioned actor: it needs no env transform (InitTracker, ...)
        self.collector = Collector(self.env, _ExplorationPolicy(self.low), frames_per_batch=B, total_frames=-1,
                                   device=cfg.device, auto_register_policy_transforms=False)
        self.collector.set_seed(seed + 2)
        self._env_steps = 0

    def episodes(self):
        """Yield the number of training episodes that ended, after writing the collected steps."""
        for batch in self.collector:
            batch = batch.reshape(-1) if self.her is None else batch
            self._env_steps += batch.numel()
            ended = int(batch["next", "done"].sum())
            data = self.her.add(batch) if self.her is not None else batch.exclude("collector")
            if data.batch_size[0]:
                self.low_buffer.extend(data.exclude("collector", "relabelled") if "collector" in data.keys()
                                       else data)
            if ended:
                yield TensorDict(success=batch["next", "terminated"].reshape(-1)[batch["next", "done"].reshape(-1)],
                                 batch_size=[ended])

    @property
    def env_steps(self) -> int:
        return self._env_steps

    def update(self, n_episodes: int) -> dict:
        losses = self._update(self.low, self.low_buffer, n_episodes * self.cfg.agent.low.updates_per_episode)
        return {} if losses is None else {f"low/{k}": v for k, v in losses.items()}

    def evaluate(self):
        return evaluate_flat(self.eval_env, self.low)

    def state_dict(self) -> dict:
        """Everything to continue exactly where it stopped: the agent, buffer, HER's pending
        episodes, both envs' state and RNG, and the stock collector's counters and its carrier
        (the observations the next step acts on: the collector has already reset the envs whose
        episode ended, so the env state alone does not say what the policy sees next)."""
        return {"low": self.low.state_dict(), "low_buffer": buffer_state_dict(self.low_buffer),
                "her": self.her.state_dict() if self.her is not None else None,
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
        load_buffer_state_dict(self.low_buffer, state["low_buffer"])
        if self.her is not None:
            self.her.load_state_dict(state["her"])
        self._env_steps = state["env_steps"]
        self.env.load_env_state(state["env"])
        self.eval_env.load_env_state(state["eval_env"])
        c = self.collector
        c._frames, c._iter = state["collector"]["frames"], state["collector"]["iter"]
        if "traj_pool" in state["collector"]:
            c._traj_pool.load_state_dict(state["collector"]["traj_pool"])
        c._carrier.update(TensorDict(state["carrier"], batch_size=c._carrier.batch_size, device=c._carrier.device))


class _ExplorationPolicy(torch.nn.Module):
    """The agent's exploration policy as a module a stock Collector can call."""

    def __init__(self, agent):
        super().__init__()
        self.agent = agent

    def forward(self, td):
        return self.agent.act(td, explore=True)


def _due(prev: int, now: int, every: int) -> bool:
    return every > 0 and now // every > prev // every


def train(cfg, run_dir: str | Path, timer: PhaseTimer | None = None) -> dict:
    """Run (or resume) the training described by a validated ``cfg`` in ``run_dir``; returns
    the summary (also written to ``summary.json``). ``timer`` (benchmarks) records the time of
    each phase: collect (with the collector's own phases), updates, evaluation."""
    run_dir = Path(run_dir)
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    if int(cfg.threads) == 0:  # auto (train.py resolves it knowing the launcher's parallel jobs)
        cfg.threads = auto_threads()
    torch.set_num_threads(int(cfg.threads))
    ckpt = load_checkpoint(latest_checkpoint(run_dir)) if cfg.resume else None
    seed = int(cfg.seed)
    torch.manual_seed(seed)
    learner = (LRGPLearner if cfg.algorithm == "lrgp" else FlatLearner)(cfg, seed)
    episode, elapsed, curve, last_eval = 0, 0.0, [], {}
    if ckpt is not None:
        learner.load_state_dict(ckpt["learner"])
        set_rng_state(ckpt["rng"])
        episode, elapsed, curve = ckpt["episode"], ckpt["wall_time_s"], ckpt["curve"]
        learner.updates = ckpt.get("updates", 0)
        # the last evaluation: a resumed run that had already finished does not evaluate again
        last_eval = ckpt.get("last_eval", {})
    if episode > int(cfg.train.episodes):
        from ..config import ConfigError

        raise ConfigError(f"config error at 'train.episodes': {cfg.train.episodes}, but the resumed run has "
                          f"already trained {episode} episodes")
    OmegaConf.save(cfg, run_dir / "config.yaml")
    csv_file = EvalCSV(run_dir / "eval.csv", resume_episode=episode if ckpt is not None else None)
    logger = make_logger(cfg.logger.backend, run_dir, f"{cfg.algorithm}_{cfg.env.name}_seed{seed}",
                         cfg.logger.project, **dict(cfg.logger.kwargs))
    total = int(cfg.train.episodes)
    progress = Progress(total, cfg.train.progress, cfg.train.log_every, start_episode=episode,
                        log_file=run_dir / "train.log")
    progress.log(f"{'resumed at episode ' + str(episode) if ckpt is not None else 'started'}: {cfg.algorithm} "
                 f"on {cfg.env.name}, seed {seed}, {total} episodes; {describe_machine()}, {cfg.threads} torch "
                 f"thread(s)")  # wall times compare only on one machine (docs/speed.md, "Two CPU models")
    t0 = time.perf_counter() - elapsed
    recent = []

    def wall():
        return time.perf_counter() - t0

    def evaluate():
        metrics = episode_metrics(learner.evaluate())
        row = {"episode": episode, "env_steps": learner.env_steps, **metrics, **learner.sizes(),
               "wall_time_s": wall()}
        csv_file.append(row)
        curve.append((episode, metrics["success_rate"]))
        if logger is not None:
            for k, v in row.items():
                if k != "episode" and v is not None and not (isinstance(v, float) and math.isnan(v)):
                    logger.log_scalar(f"eval/{k}", float(v), step=episode)
        return row

    last_checkpoint = [time.perf_counter()]

    def checkpoint():
        last_checkpoint[0] = time.perf_counter()
        save_atomic({"episode": episode, "wall_time_s": wall(), "curve": curve, "rng": rng_state(),
                     "updates": learner.updates, "last_eval": last_eval,
                     "learner": learner.state_dict(), "config": OmegaConf.to_container(cfg, resolve=True)},
                    run_dir / "checkpoints" / "last.pt")

    learner.set_episode(episode)
    stopped = False  # by train.stop_at_success
    if episode < total:
        timer = timer or PhaseTimer(enabled=False)
        if isinstance(learner.collector, HierarchicalCollector):
            learner.collector.timer = timer
        episodes = learner.episodes()
        while True:
            with timer("collect"):
                stats = next(episodes, None)
            if stats is None:
                break
            prev, n = episode, stats.shape[0]
            episode += n
            recent.extend(stats["success"].tolist())
            recent = recent[-100:]
            learner.set_episode(episode)
            with timer("updates"):
                losses = learner.update(n)
            if _due(prev, episode, cfg.eval.every) or episode >= total:  # the last one before the last progress line
                with timer("evaluation"):
                    last_eval = evaluate()
            if logger is not None and _due(prev, episode, cfg.train.log_every):
                logger.log_scalar("train/success_rate", sum(recent) / len(recent), step=episode)
                for k, v in losses.items():
                    if v.numel() == 1:  # some losses also return per-sample values (TD3's pred/target values)
                        logger.log_scalar(f"train/{k}", float(v), step=episode)
            progress.update(episode, train_success=sum(recent) / len(recent),
                            test_success=last_eval.get("success_rate", float("nan")))
            minutes = float(cfg.train.checkpoint_minutes)
            if _due(prev, episode, cfg.train.checkpoint_every) or (
                    minutes > 0 and time.perf_counter() - last_checkpoint[0] >= 60 * minutes):
                checkpoint()
            target = cfg.train.stop_at_success
            stopped = (target is not None and last_eval.get("episode") == episode
                       and last_eval["success_rate"] >= target)
            if episode >= total or stopped:
                break
    progress.close()
    if stopped:
        progress.log(f"stopped at episode {episode}: test success {last_eval['success_rate']:.3f} >= "
                     f"train.stop_at_success={cfg.train.stop_at_success}")
    if not last_eval or last_eval["episode"] != episode:
        last_eval = evaluate()
    checkpoint()
    learner.collector.shutdown()
    w = wall()
    auc = sum(s for _, s in curve) / len(curve) if curve else float("nan")
    # every eval.csv metric column, null where it does not apply (a flat baseline), so that all runs'
    # summaries have the same keys (docs/design.md, "A training run writes")
    summary = {**{k: last_eval.get(k) for k in EVAL_COLUMNS if k not in ("episode", "wall_time_s", "env_steps")},
               "episodes": episode, "env_steps": learner.env_steps, "wall_time_s": w,
               "episodes_per_s": episode / w if w > 0 else float("nan"), "success_auc": auc, "updates": learner.updates}
    write_summary(run_dir / "summary.json", summary)
    progress.log(f"done: {episode} episodes, test success {summary['success_rate']:.3f}, {w:.1f} s")
    return summary
