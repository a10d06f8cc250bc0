"""The training loop: build a learner (:mod:`lrgp_torchrl.training.learners`), then collect,
update, evaluate, checkpoint. The loop wires; the learners, metrics (:mod:`.metrics`), run files
and checkpoints do the work."""
from __future__ import annotations

import math
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

from ..collectors import HierarchicalCollector
from .checkpoint import latest_checkpoint, load_checkpoint, rng_state, save_atomic, set_rng_state
from .learners import FlatLearner, LRGPLearner, evaluate_flat  # noqa: F401  (evaluate_flat: re-exported)
from .metrics import EVAL_COLUMNS, episode_metrics, success_auc
from ..utils.machine import describe_machine, set_torch_threads
from ..utils.timing import PhaseTimer
from .progress import Progress
from .run_files import EvalCSV, make_logger, write_summary

__all__ = ["train", "LRGPLearner", "FlatLearner", "evaluate_flat"]


def _due(prev: int, now: int, every: int) -> bool:
    return every > 0 and now // every > prev // every


def train(cfg, run_dir: str | Path, timer: PhaseTimer | None = None) -> dict:
    """Run (or resume) the training described by a validated ``cfg`` in ``run_dir``; returns
    the summary (also written to ``summary.json``). ``timer`` (benchmarks) records the time of
    each phase: collect (with the collector's own phases), updates, evaluation."""
    run_dir = Path(run_dir)
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    # 0: auto (train.py resolves it first, knowing the launcher's parallel jobs)
    cfg.threads = set_torch_threads(cfg.threads)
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
    B = int(cfg.train.num_envs)
    if 0 < total - episode < B:
        # the B episodes run side by side: the run stops at the first tick at which `total` have ended
        progress.log(f"note: {total - episode} episode(s) to go with {B} in parallel (train.num_envs): the run stops "
                     f"at the first tick at which at least {total} have ended, up to {B - 1} more; "
                     f"train.num_envs={max(1, total - episode)} runs exactly as many")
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

    last_checkpoint = time.perf_counter()
    every_s = 60 * float(cfg.train.checkpoint_minutes)  # 0: no checkpoints by time

    def checkpoint():
        nonlocal last_checkpoint
        last_checkpoint = time.perf_counter()
        save_atomic({"episode": episode, "wall_time_s": wall(), "curve": curve, "rng": rng_state(),
                     "updates": learner.updates, "last_eval": last_eval,
                     "learner": learner.state_dict(), "config": OmegaConf.to_container(cfg, resolve=True)},
                    run_dir / "checkpoints" / "last.pt")

    learner.set_episode(episode)
    stopped = False  # by train.stop_at_success
    try:  # (the bar's log redirection is undone however the loop ends)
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
                if _due(prev, episode, cfg.train.checkpoint_every) or (
                        every_s > 0 and time.perf_counter() - last_checkpoint >= every_s):
                    checkpoint()
                target = cfg.train.stop_at_success
                stopped = (target is not None and last_eval.get("episode") == episode
                           and last_eval["success_rate"] >= target)
                if episode >= total or stopped:
                    break
    except BaseException:
        # a crash or Ctrl-C: flush what the torchrl logger holds (tensorboard's writer keeps up to two
        # minutes of scalars in memory) before the error propagates; the checkpoint by time bounds
        # the training lost
        if logger is not None:
            try:
                logger.close()
            except Exception:  # noqa: BLE001  (the original error is the one to report)
                pass
        raise
    finally:
        progress.close()
    if stopped:
        progress.log(f"stopped at episode {episode}: test success {last_eval['success_rate']:.3f} >= "
                     f"train.stop_at_success={cfg.train.stop_at_success}")
    if not last_eval or last_eval["episode"] != episode:
        last_eval = evaluate()
    checkpoint()
    learner.collector.shutdown()
    w = wall()
    auc = success_auc(curve)
    # every eval.csv metric column, null where it does not apply (a flat baseline), so that all runs'
    # summaries have the same keys (docs/design.md, "A training run writes")
    summary = {**{k: last_eval.get(k) for k in EVAL_COLUMNS if k not in ("episode", "wall_time_s", "env_steps")},
               "episodes": episode, "env_steps": learner.env_steps, "wall_time_s": w,
               "episodes_per_s": episode / w if w > 0 else float("nan"), "success_auc": auc, "updates": learner.updates}
    write_summary(run_dir / "summary.json", summary)
    if logger is not None:
        logger.close()  # torchrl's flush and close (tensorboard's writer, wandb's run), not left to teardown
    progress.log(f"done: {episode} episodes, test success {summary['success_rate']:.3f}, {w:.1f} s")
    return summary
