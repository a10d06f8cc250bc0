"""Evaluate a trained run: rebuild its learner from the run directory, run deterministic test
episodes, print the metrics of ``eval.csv`` and optionally record one episode.

    python evaluate.py outputs/minigrid_empty/lrgp/<run dir>
    python evaluate.py <run dir> --episodes 100 --seed 123 --json metrics.json
    python evaluate.py <run dir> --episodes 10 --gif episode.gif      # test episode 0, frame by frame
    python evaluate.py <run dir> --mp4 episode.mp4                    # needs imageio + imageio-ffmpeg

The run directory is one that ``train.py`` wrote: ``config.yaml`` (the run's config) and
``checkpoints/last.pt``. The learner (``LRGPLearner`` or ``FlatLearner``, by the config's
``algorithm``) is built from the saved config with an evaluation env of ``--episodes`` parallel
episodes seeded with ``--seed`` (default: the seed of the run's own evaluation env,
``seed + eval.seed_offset``), the trained policies are loaded, and every env runs one test episode
exactly as the training loop evaluates (deterministic policies, epsilon 0; for LRGP the goal
proposer, the low agent, the reachability table and the visited-goal history of the checkpoint).
The metrics are :func:`lrgp_torchrl.training.metrics.episode_metrics`, the columns of ``eval.csv``.

With ``--gif`` / ``--mp4`` test episode 0 is recorded: for LRGP one frame after each tick of the
hierarchical collector, drawn with the current goal stack (thesis Figures 5.2 and 5.3); for a
flat baseline one frame after each env step.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

__all__ = ["EvaluationError", "load_learner", "run_test_episodes", "evaluate_run", "main"]


class EvaluationError(RuntimeError):
    """The run directory, its checkpoint or an option is unusable; the message says why."""


def _check_run_dir(run_dir) -> tuple[Path, Path, Path]:
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise EvaluationError(f"run directory {str(run_dir)!r} does not exist")
    if not run_dir.is_dir():
        raise EvaluationError(f"{str(run_dir)!r} is not a directory (expected a run directory of train.py)")
    config, ckpt = run_dir / "config.yaml", run_dir / "checkpoints" / "last.pt"
    if not config.is_file():
        raise EvaluationError(f"{str(run_dir)!r} has no config.yaml: not a run directory written by train.py")
    if not ckpt.is_file():
        raise EvaluationError(f"{str(run_dir)!r} has no checkpoint at {ckpt} (the run wrote none yet?)")
    return run_dir, config, ckpt


def _check_video_writer():
    """imageio with its ffmpeg plugin, or a clear error."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401
    except ImportError as err:
        raise EvaluationError(f"--mp4 needs imageio and imageio-ffmpeg ({err}); install them with "
                              f"`pip install imageio imageio-ffmpeg`, or record a GIF with --gif") from None
    return imageio


def load_learner(run_dir, episodes: int | None = None, seed: int | None = None, device: str | None = None,
                 test_retry: str | None = None):
    """The learner of a run, rebuilt from its ``config.yaml`` with an evaluation env of
    ``episodes`` parallel episodes (default: the run's ``eval.episodes``) seeded with ``seed``
    (default: ``cfg.seed + cfg.eval.seed_offset``, the run's own evaluation seed), with the
    trained policies of ``checkpoints/last.pt`` loaded.

    Returns ``(learner, cfg, info)``; ``info`` holds ``checkpoint_episode``, ``test_episodes`` and
    ``seed``. Only what evaluation uses is loaded (agents, reachability, visited goals), not the
    replay buffers or the training collector's state.
    """
    run_dir, config_path, ckpt_path = _check_run_dir(run_dir)
    import torch
    from omegaconf.errors import OmegaConfBaseException

    from lrgp_torchrl.config import ConfigError, load_saved_config, validate
    from lrgp_torchrl.training.checkpoint import load_checkpoint
    from lrgp_torchrl.training.learners import FlatLearner, LRGPLearner

    try:
        cfg = load_saved_config(config_path)
    except (ConfigError, OmegaConfBaseException, OSError, ValueError) as err:
        raise EvaluationError(f"cannot read {config_path}: {err}") from None
    if episodes is None:
        episodes = int(cfg.eval.episodes)
    if not isinstance(episodes, int) or episodes < 1:
        raise EvaluationError(f"--episodes must be a positive integer, got {episodes!r}")
    if seed is None:
        seed = int(cfg.seed) + int(cfg.eval.seed_offset)
    cfg.eval.episodes = episodes
    # the learner seeds its eval env with cfg.seed + cfg.eval.seed_offset
    cfg.eval.seed_offset = int(seed) - int(cfg.seed)
    cfg.train.num_envs = 1  # the training env is built but never stepped
    cfg.resume = None
    if device is not None:
        cfg.device = device
    if test_retry is not None:
        if cfg.algorithm != "lrgp":
            raise EvaluationError(f"--test-retry applies to LRGP runs only, this run is {cfg.algorithm!r}")
        cfg.lrgp.test_retry = test_retry
    try:
        validate(cfg)
    except ConfigError as err:
        # a bad --device / --test-retry is the command line's, not the run's config file's
        for option, key, value in (("--device", "device", device), ("--test-retry", "lrgp.test_retry", test_retry)):
            if value is not None and err.key == key:
                raise EvaluationError(f"{option} {value}: {err.detail}") from None
        raise EvaluationError(f"{config_path}: {err}") from None
    try:
        ckpt = load_checkpoint(ckpt_path, map_location=cfg.device)
        state = ckpt["learner"]
    except Exception as err:  # a truncated or foreign file: say which
        raise EvaluationError(f"cannot load checkpoint {ckpt_path} (truncated, or not written by train.py?): "
                              f"{type(err).__name__}: {err}") from None
    from lrgp_torchrl.utils import set_torch_threads

    set_torch_threads(cfg.threads)
    torch.manual_seed(int(seed))
    learner = (LRGPLearner if cfg.algorithm == "lrgp" else FlatLearner)(cfg, int(cfg.seed))
    try:
        learner.load_policy_state(state)
        if isinstance(learner, LRGPLearner):
            learner.eval_collector.generator.manual_seed(int(seed))
    except (KeyError, RuntimeError, TypeError) as err:
        raise EvaluationError(f"checkpoint {ckpt_path} does not match the run's config.yaml: "
                              f"{type(err).__name__}: {err}") from None
    info = {"checkpoint_episode": int(ckpt.get("episode", -1)), "test_episodes": episodes, "seed": int(seed)}
    return learner, cfg, info


class _RecordingEnv:
    """A batched env seen through :func:`~lrgp_torchrl.training.loop.evaluate_flat`: every
    step is passed on, and env 0 is drawn after reset and after each step until its episode ends."""

    def __init__(self, env):
        self._env = env
        self.frames = []
        self._alive = False

    def __getattr__(self, name):
        return getattr(self._env, name)

    def reset(self, *args, **kwargs):
        td = self._env.reset(*args, **kwargs)
        self.frames.append(self._env.render(index=0))
        self._alive = True
        return td

    def step(self, td):
        out = self._env.step(td)
        if self._alive:
            self.frames.append(self._env.render(index=0))
            self._alive = not bool(out["next", "done"].reshape(-1)[0])
        return out


def _lrgp_episodes(collector, record: bool):
    """The B test episodes of the evaluation collector, drawing env 0 with its goal stack after
    the reset and after each tick while its episode lasts."""
    frames = []

    def draw(c, alive):
        if bool(alive[0]):
            depth = int(c.stack.depth[0])
            frames.append(c.env.render(index=0, goal_stack=c.stack.goals[0, :depth]))

    return collector.rollout_episodes(on_tick=draw if record else None), frames


def run_test_episodes(learner, record: bool = False, stochastic: bool = False) -> tuple[dict, list]:
    """One deterministic test episode in each env of the learner's evaluation env (with
    ``stochastic``, flat agents only: the training policy's sampled actions); returns the metrics
    (:func:`~lrgp_torchrl.training.metrics.episode_metrics`) and, with ``record``, the frames of
    episode 0 (uint8 ``[H, W, 3]`` arrays)."""
    from lrgp_torchrl.training.learners import LRGPLearner, evaluate_flat
    from lrgp_torchrl.training.metrics import episode_metrics

    if isinstance(learner, LRGPLearner):
        if stochastic:
            raise EvaluationError("--stochastic applies to flat runs only (an LRGP test episode has no "
                                  "single stochastic counterpart: proposals, reachability, visited goals)")
        stats, frames = _lrgp_episodes(learner.eval_collector, record)
    elif record:
        env = _RecordingEnv(learner.eval_env)
        stats, frames = evaluate_flat(env, learner.low, explore=stochastic), env.frames
    else:
        stats, frames = evaluate_flat(learner.eval_env, learner.low, explore=stochastic), []
    return episode_metrics(stats), frames


def evaluate_run(run_dir, episodes: int | None = None, seed: int | None = None, record: bool = False,
                 device: str | None = None, test_retry: str | None = None,
                 stochastic: bool = False) -> tuple[dict, list, dict]:
    """:func:`load_learner` then :func:`run_test_episodes`: ``(metrics, frames, info)``."""
    learner, cfg, info = load_learner(run_dir, episodes, seed, device, test_retry)
    metrics, frames = run_test_episodes(learner, record=record, stochastic=stochastic)
    info = {**info, "algorithm": str(cfg.algorithm), "env": str(cfg.env.name), "stochastic": bool(stochastic)}
    return metrics, frames, info


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def format_table(metrics: dict) -> str:
    """The metrics as a two-column text table, in ``eval.csv``'s column order."""
    from lrgp_torchrl.training.metrics import EVAL_COLUMNS

    keys = [k for k in EVAL_COLUMNS if k in metrics] + sorted(set(metrics) - set(EVAL_COLUMNS))
    w = max(len("metric"), *(len(k) for k in keys))
    lines = [f"{'metric':<{w}}  value", f"{'-' * w}  -----"]
    lines += [f"{k:<{w}}  {_fmt(metrics[k])}" for k in keys]
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Evaluate a train.py run directory on deterministic test episodes.")
    p.add_argument("run_dir", help="a run directory of train.py (config.yaml, checkpoints/last.pt)")
    p.add_argument("--episodes", type=int, default=None, help="test episodes, run in parallel (default: eval.episodes)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the test env (default: the run's evaluation seed, seed + eval.seed_offset)")
    p.add_argument("--device", default=None, help="device (default: the run's)")
    p.add_argument("--test-retry", default=None,
                   help="LRGP: which penalised proposals are retried with noise, 'not_allowed' or 'penalised' "
                        "(default: the run's lrgp.test_retry; checked like the config key)")
    p.add_argument("--stochastic", action="store_true",
                   help="flat runs: act with the training policy (sampled / epsilon-greedy actions) instead of "
                        "the greedy one, a diagnostic (SB3's deterministic=False)")
    p.add_argument("--json", metavar="PATH", default=None, help="also write the metrics as JSON")
    p.add_argument("--gif", metavar="PATH", default=None, help="record test episode 0 as an animated GIF")
    p.add_argument("--mp4", metavar="PATH", default=None, help="record test episode 0 as MP4 (imageio + ffmpeg)")
    p.add_argument("--fps", type=float, default=5.0, help="frames per second of --gif / --mp4 (default 5)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.episodes is not None and args.episodes < 1:
            raise EvaluationError(f"--episodes must be >= 1, got {args.episodes}")
        if not args.fps > 0:
            raise EvaluationError(f"--fps must be positive, got {args.fps}")
        _check_run_dir(args.run_dir)
        for flag, out in (("--gif", args.gif), ("--mp4", args.mp4), ("--json", args.json)):
            if out is not None and not Path(out).resolve().parent.is_dir():
                raise EvaluationError(f"{flag} {out}: the directory {Path(out).resolve().parent} does not exist")
        imageio = _check_video_writer() if args.mp4 else None
        record = bool(args.gif or args.mp4)
        metrics, frames, info = evaluate_run(args.run_dir, args.episodes, args.seed, record=record,
                                             device=args.device, test_retry=args.test_retry,
                                             stochastic=args.stochastic)
    except EvaluationError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"run {args.run_dir}: {info['algorithm']} on {info['env']}, checkpoint at episode "
          f"{info['checkpoint_episode']}; {info['test_episodes']} "
          f"{'stochastic' if args.stochastic else 'deterministic'} test episodes, seed {info['seed']}")
    print(format_table(metrics))
    if args.json:
        clean = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in metrics.items()}
        out = {"run_dir": str(args.run_dir), **info, **clean}
        Path(args.json).write_text(json.dumps(out, indent=2, sort_keys=True) + "\n")
        print(f"wrote {args.json}")
    if args.gif:
        from lrgp_torchrl.envs.render import save_gif

        save_gif(frames, args.gif, fps=args.fps)
        print(f"wrote {args.gif} ({len(frames)} frames of test episode 0)")
    if args.mp4:
        imageio.mimwrite(args.mp4, frames, fps=args.fps)
        print(f"wrote {args.mp4} ({len(frames)} frames of test episode 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
