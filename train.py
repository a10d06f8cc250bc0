"""Train LRGP or a flat baseline, configured by Hydra (conf/).

    python train.py                                     # LRGP on Simple MiniGrid Empty 15x15
    python train.py env=minigrid_empty agent.high=sac
    python train.py env=minigrid_fourrooms seed=1 train.num_envs=16
    python train.py algo=ddqn_her env.size=7 train.episodes=500
    python train.py -m seed=0,1,2 agent.high=sac,td3     # a sweep (hydra/launcher=joblib: in parallel)
    python train.py resume=outputs/.../<run dir> train.episodes=20000

The run directory (Hydra's, or the resumed one) receives eval.csv, summary.json, config.yaml,
checkpoints/ and logs/. Returns the area under the test-success curve (for sweepers).
"""
from __future__ import annotations

import os
import sys

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from lrgp_torchrl.config import ConfigError, register_configs, resolve_resume, unused_overrides, validate_all  # noqa: E402

register_configs()


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    hc = HydraConfig.get()
    try:
        cfg, run_dir = resolve_resume(cfg, hc.runtime.output_dir, list(hc.overrides.task))
        # a resumed run's config is the saved one: this command's (default) group choices say nothing about it
        validate_all(cfg, choices=None if cfg.resume else dict(hc.runtime.choices))
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        _discard_unused_run_dir(hc.runtime.output_dir)
        raise SystemExit(2)
    unused = unused_overrides(cfg.algorithm, list(hc.overrides.task))
    if unused:  # a sweep over algo=lrgp,ddqn_her agent.high=sac,td3 runs the flat jobs too: a note, not an error
        print(f"note: algo={cfg.algorithm} is a flat baseline with no high level; {' '.join(unused)} "
              f"{'has' if len(unused) == 1 else 'have'} no effect on it", file=sys.stderr)
    from lrgp_torchrl.utils import set_torch_threads

    cfg.threads = set_torch_threads(cfg.threads, _jobs_side_by_side(hc))
    from lrgp_torchrl.training.loop import train

    try:
        summary = train(cfg, run_dir)
    except ConfigError as err:  # e.g. a resume asking for fewer episodes than the run has done
        print(f"error: {err}", file=sys.stderr)
        if run_dir != hc.runtime.output_dir:  # a resume: its own Hydra folder, <run>/resumes/<date>
            _discard_unused_run_dir(hc.runtime.output_dir)
        raise SystemExit(2)
    print(f"done: {summary['episodes']} episodes, test success {summary['success_rate']:.3f}, "
          f"{summary['wall_time_s']:.1f} s ({summary['episodes_per_s']:.1f} episodes/s); run dir {run_dir}")
    return float(summary["success_auc"])


def _jobs_side_by_side(hc) -> int:
    """How many runs of this invocation share the machine's cores: a multirun's parallel jobs
    (``hydra.launcher.n_jobs`` of the joblib launcher; -1 is one per core), else 1."""
    from hydra.types import RunMode

    if hc.mode != RunMode.MULTIRUN:
        return 1
    n_jobs = hc.launcher.get("n_jobs", 1) if hc.launcher is not None else 1
    if n_jobs is None or int(n_jobs) < 0:
        from lrgp_torchrl.utils import usable_cores

        return usable_cores()
    return max(1, int(n_jobs))


def _discard_unused_run_dir(path: str, root: str | None = None) -> None:
    """Remove the directory Hydra made for a run that failed its config check, if it holds
    nothing but Hydra's own files (``.hydra/`` and an empty ``train.log``), and the folders above
    it that are left empty, up to but not including the top folder under ``root`` (default: the
    working directory; ``outputs/`` itself stays): a typo leaves no clutter under outputs/ (such as
    an empty ``outputs/pendulum/lrgp/``). Nothing outside ``root`` but the run dir itself is removed."""
    import shutil
    from pathlib import Path

    p = Path(path).absolute()
    if not p.is_dir():
        return
    names = {c.name for c in p.iterdir()}
    log = p / "train.log"
    if not (names <= {".hydra", "train.log"} and (not log.exists() or log.stat().st_size == 0)):
        return
    shutil.rmtree(p, ignore_errors=True)
    root = Path(root if root is not None else os.getcwd()).absolute()
    for parent in p.parents:
        # stop at the top folder under root (outputs/, multirun/), at root, or outside it
        if parent.parent == root or root not in parent.parents:
            break
        try:
            parent.rmdir()  # only if empty
        except OSError:
            break


def _resume_run_dir(argv: list[str]) -> list[str]:
    """A resumed run keeps Hydra's own files (.hydra/, train.log) inside the run it resumes
    (``<run dir>/resumes/<date>``) instead of a new, nearly empty folder under outputs/."""
    resume = [a.split("=", 1)[1] for a in argv if a.startswith("resume=")]
    if resume and resume[-1] not in ("", "null") and not any(a.startswith("hydra.run.dir=") for a in argv):
        if not os.path.isfile(os.path.join(resume[-1], "checkpoints", "last.pt")):
            # fail before Hydra creates any directory (it would make <path>/resumes/... otherwise)
            print(f"error: resume={resume[-1]!r}: not a run directory with config.yaml and checkpoints/last.pt",
                  file=sys.stderr)
            raise SystemExit(2)
        argv = [*argv, f"hydra.run.dir={resume[-1]}/resumes/${{now:%Y-%m-%d_%H-%M-%S}}"]
    return argv


def _exit_without_teardown() -> None:
    """End the process now that every run has written its files, with the first two steps of
    CPython's own exit, in its order: ``threading._shutdown`` (the threading exit hooks, e.g. the
    shutdown of a launcher's or compiler's worker pools, then a wait for non-daemon threads) and the
    ``atexit`` handlers (logging's flush, loggers' shutdowns); then the standard streams are
    flushed and the process ends. What is skipped is the interpreter's teardown of the modules
    torch, tensordict, torchrl, dynamo and inductor import: 1-1.5 s of every run on the 2-core
    machine after its last line (docs/speed.md, "A faster exit"). Where either step is missing
    (not CPython), the process exits as usual."""
    import atexit
    import threading

    shutdown_threads = getattr(threading, "_shutdown", None)
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if shutdown_threads is None or run_exit_handlers is None:
        return
    shutdown_threads()
    run_exit_handlers()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    sys.argv = [sys.argv[0], *_resume_run_dir(sys.argv[1:])]
    main()  # (a failure exits through SystemExit, the usual way)
    _exit_without_teardown()
