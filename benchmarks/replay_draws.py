"""Time a level's updates with its replay batches drawn one by one against drawn at once.

``LRGPLearner.update`` draws the batches of a level's n updates with one ``sample()`` cut into n
views (``lrgp_torchrl.data.sample_batches``: the same batches, since each buffer samples from a
generator of its own). This script times both ways on one learner, in one process, alternating
blocks, and prints microseconds per update (median and best of the rounds):

- ``one_by_one``: ``agent.update(buffer.sample())`` n times (the learner before 2026-12-22);
- ``at_once``: ``for batch in sample_batches(buffer, n): agent.update(batch)`` (the learner now).

The learner is a finished run's (``--run DIR``: its config and ``checkpoints/last.pt``, full
buffers and trained networks), or a fresh one whose buffers ``--fill`` training episodes fill
(Hydra overrides after the options, e.g. ``env=minigrid_fourrooms``).

    python benchmarks/replay_draws.py --run outputs/<date>/<time>
    python benchmarks/replay_draws.py --fill 640 env=minigrid_fourrooms
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from lrgp_torchrl.config import register_configs, validate_all  # noqa: E402
from lrgp_torchrl.data import sample_batches  # noqa: E402
from lrgp_torchrl.training.checkpoint import latest_checkpoint, load_checkpoint  # noqa: E402
from lrgp_torchrl.training.learners import LRGPLearner  # noqa: E402
from lrgp_torchrl.utils import describe_machine, usable_cores  # noqa: E402


def one_by_one(agent, buffer, n):
    for _ in range(n):
        agent.update(buffer.sample())


def at_once(agent, buffer, n):
    for batch in sample_batches(buffer, n):
        agent.update(batch)


def learner_from(args) -> LRGPLearner:
    if args.run is not None:
        state = load_checkpoint(latest_checkpoint(args.run))
        cfg = OmegaConf.create(state["config"])
        learner = LRGPLearner(cfg, int(cfg.seed))
        learner.load_state_dict(state["learner"])
        return learner
    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["logger=none", "train.progress=none", *args.overrides])
    validate_all(cfg)
    if cfg.algorithm != "lrgp":
        raise SystemExit(f"replay_draws.py times LRGP's two levels; got algorithm={cfg.algorithm!r}")
    learner = LRGPLearner(cfg, int(cfg.seed))
    learner.set_episode(0)
    episodes, done = learner.episodes(), 0
    while done < args.fill:
        done += next(episodes).shape[0]
    return learner


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, default=None, help="a finished run's directory (its last checkpoint)")
    p.add_argument("--fill", type=int, default=200, help="without --run: training episodes that fill the buffers")
    p.add_argument("--n", type=int, nargs="+", default=[5, 10], help="updates per call (5 per ended episode)")
    p.add_argument("--calls", type=int, default=20, help="calls per timed block")
    p.add_argument("--rounds", type=int, default=8, help="timed blocks per way, alternating")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: the cores this process may use)")
    p.add_argument("overrides", nargs="*", help="Hydra overrides of the fresh learner (without --run)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads if args.threads > 0 else usable_cores())
    learner = learner_from(args)
    print(f"{describe_machine()}; torch threads {torch.get_num_threads()}; low buffer {len(learner.low_buffer)}, "
          f"high buffer {len(learner.high_buffer)} transitions")
    print("| level | n | one_by_one us/update (best) | at_once us/update (best) | saved |")
    print("|---|---:|---:|---:|---:|")
    for name, agent, buffer in (("low", learner.low, learner.low_buffer), ("high", learner.high, learner.high_buffer)):
        if len(buffer) < buffer.batch_size:
            raise SystemExit(f"the {name} buffer holds {len(buffer)} transitions, fewer than a batch: use a larger --fill")
        for n in args.n:
            times = {one_by_one: [], at_once: []}
            for way in times:  # warm-up
                way(agent, buffer, n)
            for _ in range(args.rounds):
                for way, out in times.items():
                    t = time.perf_counter()
                    for _ in range(args.calls):
                        way(agent, buffer, n)
                    out.append((time.perf_counter() - t) / (args.calls * n) * 1e6)
            a, b = (statistics.median(times[w]) for w in (one_by_one, at_once))
            print(f"| {name} ({agent.algorithm}) | {n} | {a:.0f} ({min(times[one_by_one]):.0f}) | "
                  f"{b:.0f} ({min(times[at_once]):.0f}) | {a - b:.0f} |", flush=True)


if __name__ == "__main__":
    main()
