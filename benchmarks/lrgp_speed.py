"""Speed benchmark: LRGP with the thesis's settings on FourRooms 15x15, and flat DDQN+HER, in one run.

For each number of parallel episodes B it trains a fresh run for ``--episodes`` training episodes
(with the usual evaluation schedule, ``eval.every=50 eval.episodes=50``) and prints, per training
episode, the time of each phase (collect = decide + act + bookkeeping, HER, high-level expansion,
reachability, updates, evaluation), env steps/s and updates/s, so that ratios are read from one
machine at one time.

    python benchmarks/lrgp_speed.py                       # B = 1, 4, 16, 64; 300 episodes each
    python benchmarks/lrgp_speed.py --B 1 16 --episodes 300 --env minigrid_fourrooms
    python benchmarks/lrgp_speed.py --eager               # eager updates (agent.*.compile=false)
    python benchmarks/lrgp_speed.py --json speed.json     # also the rows as JSON, for plot_speed.py

Updates run as ``train.py`` runs them by default (compiled where a C++ compiler is present, the
stored compiled updates loaded: ``agent.*.compile=null``); the header says which. On a machine
that has not built them yet, the first run builds them (tens of seconds, counted in its first row's
updates): run it once before timing. Until 2026-12-22
this script pinned eager updates instead: the rows of docs/speed.md measured before then are eager
unless their command adds ``agent.*.compile=true``, and ``--eager`` reproduces them.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402

from lrgp_torchrl.config import register_configs, validate_all  # noqa: E402
from lrgp_torchrl.modules.fused import resolve_compile  # noqa: E402
from lrgp_torchrl.training.loop import train  # noqa: E402
from lrgp_torchrl.utils import PhaseTimer, describe_machine  # noqa: E402

register_configs()

PHASES = ("collect", "her", "expansion", "reachability", "updates", "evaluation")


#: what --eager adds before the user's overrides (which still win)
EAGER = ["agent.low.compile=false", "agent.high.compile=false"]


def run(algo: str, env: str, B: int, episodes: int, extra: list[str]) -> dict:
    overrides = [f"algo={algo}", f"env={env}", f"train.num_envs={B}", f"train.episodes={episodes}",
                 "eval.every=50", "eval.episodes=50", "logger=none", "train.progress=none",
                 "train.checkpoint_every=0", *extra]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    validate_all(cfg)
    timer = PhaseTimer(enabled=True)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        summary = train(cfg, d, timer=timer)
        wall = time.perf_counter() - t0
    tot = dict(timer.totals)
    collect = tot.get("collect", 0.0) - sum(tot.get(k, 0.0) for k in ("her", "expansion", "reachability"))
    row = {"algo": algo, "B": B, "threads": int(cfg.threads), "episodes": summary["episodes"], "wall_s": wall,
           # as configured (agent.*.compile resolved); a build that fails falls back to eager with a warning
           "compiled": bool(resolve_compile(cfg.agent.low.compile))
           or (algo == "lrgp" and bool(resolve_compile(cfg.agent.high.compile))),
           "s_per_episode": wall / summary["episodes"], "env_steps_per_s": summary["env_steps"] / wall,
           "updates_per_s": summary["updates"] / wall, "success": summary["success_rate"],
           "collect": collect, **{k: tot.get(k, 0.0) for k in PHASES if k != "collect"}}
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--B", type=int, nargs="+", default=[1, 4, 16, 64])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--env", default="minigrid_fourrooms")
    p.add_argument("--no-flat", action="store_true", help="skip the flat DDQN+HER rows")
    p.add_argument("--eager", action="store_true",
                   help="eager updates (agent.*.compile=false; this script's default until 2026-12-22)")
    p.add_argument("--json", type=Path, default=None,
                   help="also write the header and the rows (phases in ms per training episode) to this JSON file")
    p.add_argument("overrides", nargs="*", help="extra Hydra overrides for every run")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for algo in ("lrgp",) + (() if args.no_flat else ("ddqn_her",)):
        for B in args.B:
            rows.append(run(algo, args.env, B, args.episodes, (EAGER if args.eager else []) + args.overrides))
            print(f"done {algo} B={B}: {rows[-1]['s_per_episode'] * 1e3:.1f} ms/episode", file=sys.stderr)
    # each run sets torch's threads from its config (`threads=N` among the overrides; default 0: the usable cores)
    compiled = sorted({"compiled" if r["compiled"] else "eager" for r in rows})
    print(f"\n{args.env}, {args.episodes} training episodes per run, eval.every=50 eval.episodes=50, "
          f"updates {' and '.join(compiled)}{' (--eager)' if args.eager else ''}, "
          f"overrides: {' '.join(args.overrides) or 'none'} (later ones win); {describe_machine()}\n")
    head = ["algo", "B", "threads", "s/episode", "env steps/s", "updates/s", "success", *[f"{k} ms/ep" for k in PHASES]]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        n = r["episodes"]
        cells = [r["algo"], r["B"], r["threads"], f"{r['s_per_episode']:.4f}", f"{r['env_steps_per_s']:.0f}",
                 f"{r['updates_per_s']:.0f}", f"{r['success']:.2f}",
                 *[f"{r[k] / n * 1e3:.2f}" for k in PHASES]]
        print("| " + " | ".join(map(str, cells)) + " |")
    if args.json is not None:
        out = {"benchmark": "lrgp_speed", "env": args.env, "episodes": args.episodes, "machine": describe_machine(),
               "updates": " and ".join(compiled), "overrides": args.overrides, "date": time.strftime("%Y-%m-%d %H:%M"),
               "rows": [{**{k: r[k] for k in ("algo", "B", "threads", "episodes", "s_per_episode", "env_steps_per_s",
                                              "updates_per_s", "success")},
                         "ms_per_episode": {k: r[k] / r["episodes"] * 1e3 for k in PHASES}} for r in rows]}
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
