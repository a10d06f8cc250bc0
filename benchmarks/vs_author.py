"""Side by side with the author's code: whole-process wall time of the same FourRooms 15x15 training.

The author's ``train_lrgp.py`` (installed beside ours by ``../shared/tools/author-code.sh``, its
defaults: FourRooms 15x15, B = 1, evaluation every 50 episodes on 50 test episodes) and our
``train.py`` with its defaults and with the variants named by ``--ours``, each a fresh process,
run in turn within each round (so a slow spell of the machine hits every program alike), for
``--rounds`` rounds; it prints each program's median seconds per training episode, over the whole
process (evaluation and start-up included) and between its first and last evaluation (evaluation
included, start-up not), and their ratios to the author's. ``--to-success`` instead times our defaults
to the first evaluation at test success >= 0.9 (``train.stop_at_success=0.9``) for each seed, and
prints the episodes it took and the episodes per second beside the time.

    ../shared/tools/author-code.sh LRGP_GIT GSM_GIT /tmp/author     # once
    python benchmarks/vs_author.py --author /tmp/author --episodes 300 --rounds 3
    python benchmarks/vs_author.py --author /tmp/author --to-success --seeds 0 1 2

``--json PATH`` also writes the side by side's times per round (for ``benchmarks/plot_speed.py``).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lrgp_torchrl.utils.machine import describe_machine  # noqa: E402

#: our variants: a name and the overrides it adds to ``python train.py env=minigrid_fourrooms``
VARIANTS = {
    "defaults": [],
    "B=1": ["train.num_envs=1"],  # the thesis's one-episode-at-a-time protocol
    "B=16": ["train.num_envs=16"],
    "B=64": ["train.num_envs=64"],
    "compiled": ["agent.high.compile=true", "agent.low.compile=true"],
    "eager": ["agent.high.compile=false", "agent.low.compile=false"],
    "unstored": [],  # the defaults with the stored compiled updates switched off (VARIANT_ENV below)
}
#: environment of variants beyond their overrides: "unstored" compiles as a first run would, with
#: inductor's kernels cached but dynamo tracing again (lrgp_torchrl.utils.compile_cache off)
VARIANT_ENV = {"unstored": {"LRGP_TORCHRL_COMPILE_CACHE": "0"}}
AUTHOR_LINE = re.compile(r"Episode\s+(\d+):\s+([\d.]+)% Achieved")


def run_author(author: Path, episodes: int, seed: int | None = None) -> tuple[float, list[tuple[int, float, float]]]:
    """Wall time of the author's ``train_lrgp.py`` for ``episodes``, and its evaluations as
    (episode, success, seconds since start)."""
    cmd = [str(author / "venv/bin/python"), "-u", "train_lrgp.py", "--job_name", f"bench_{os.getpid()}",
           "--n_episodes", str(episodes)]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    env = {**os.environ, "PYTHONPATH": str(author / "gsm")}
    return _timed(cmd, author / "author", env, AUTHOR_LINE, scale=0.01)


def run_ours(overrides: list[str], episodes: int | None, extra_env: dict | None = None) -> tuple[float, list[tuple[int, float, float]]]:
    """Wall time of ``python train.py env=minigrid_fourrooms <overrides>``, whole process, and its
    evaluations read back from the run's eval.csv (episode, test success, seconds since start)."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "train.py", "env=minigrid_fourrooms", *overrides, f"hydra.run.dir={d}"]
        if episodes is not None:
            cmd.append(f"train.episodes={episodes}")
        env = {**os.environ, "RL_LOGGING_LEVEL": "WARNING", **(extra_env or {})}
        wall, _ = _timed(cmd, ROOT, env, None)
        evals = []
        lines = (Path(d) / "eval.csv").read_text().splitlines()
        head = lines[0].split(",")
        for line in lines[1:]:
            row = dict(zip(head, line.split(",")))
            evals.append((int(row["episode"]), float(row["success_rate"]), float(row["wall_time_s"])))
    return wall, evals


def _timed(cmd, cwd, env, pattern, scale=1.0):
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    evals, tail = [], []
    for line in proc.stdout:
        tail = (tail + [line])[-20:]
        if pattern is not None and (m := pattern.search(line)):
            evals.append((int(m.group(1)), float(m.group(2)) * scale, time.perf_counter() - t0))
    if proc.wait() != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{''.join(tail)}")
    return time.perf_counter() - t0, evals


def steady_rate(evals: list[tuple[int, float, float]]) -> float:
    """Seconds per training episode between a run's first and last evaluation (evaluations
    included, start-up excluded: imports, building, the compile's cache load)."""
    (e0, _, t0), (e1, _, t1) = evals[0], evals[-1]
    return (t1 - t0) / (e1 - e0) if e1 > e0 else float("nan")


def side_by_side(args) -> None:
    names = ["author", *args.ours]
    times: dict[str, list[float]] = {n: [] for n in names}
    steady: dict[str, list[float]] = {n: [] for n in names}
    for r in range(args.rounds):
        for name in names:
            if name == "author":
                wall, evals = run_author(args.author, args.episodes)
            else:
                wall, evals = run_ours(VARIANTS[name], args.episodes, VARIANT_ENV.get(name))
            times[name].append(wall)
            steady[name].append(steady_rate(evals))
            print(f"round {r + 1} {name}: {wall:.1f} s, {steady[name][-1]:.3f} s per episode between its first and "
                  f"last evaluation (episodes {evals[0][0]}-{evals[-1][0]})", flush=True)
    print(f"\n{args.episodes} FourRooms 15x15 training episodes, evaluation every 50 on 50, median of {args.rounds} "
          f"alternating rounds; {describe_machine()}. Whole process: wall time over the training episodes "
          "(start-up included); steady: seconds per episode between the first and the last evaluation "
          "(evaluations included, start-up not); author / this: the medians' ratio, then each round's "
          "(against the author's run of the same round)\n")
    print("\n".join(ratio_table(times, steady, args.episodes)))
    if args.json is not None:
        args.json.write_text(json.dumps(side_by_side_record(times, steady, args.episodes, args.ours), indent=1) + "\n")


def side_by_side_record(times: dict[str, list[float]], steady: dict[str, list[float]], episodes: int,
                        ours: list[str]) -> dict:
    """What ``--json`` writes of a side by side (read by ``benchmarks/plot_speed.py``): the machine,
    the date, our variants' overrides, and each program's wall and steady times, round by round."""
    return {"benchmark": "vs_author", "episodes": episodes, "rounds": len(times["author"]),
            "machine": describe_machine(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "overrides": {n: VARIANTS[n] for n in ours}, "wall_s": times, "steady_s_per_episode": steady}


def ratio_table(times: dict[str, list[float]], steady: dict[str, list[float]], episodes: int) -> list[str]:
    """The side by side's markdown table: each program's wall and steady times per round, their
    medians, and the author's over this program's, of the medians and round by round (above 1:
    faster than the author's). ``times`` and ``steady`` hold one value per round, ``"author"`` first."""
    ref, ref_steady = statistics.median(times["author"]), statistics.median(steady["author"])
    lines = ["| program | wall s (each round) | median s | whole process s per episode | author / this (each round) | "
             "steady s per episode (each round) | steady author / this (each round) |",
             "|---|---|---|---|---|---|---|"]

    def rounds(author, this):
        return " / ".join(f"{a / t:.2f}" for a, t in zip(author, this))

    for name in times:
        med, med_steady = statistics.median(times[name]), statistics.median(steady[name])
        label = "author's train_lrgp.py" if name == "author" else f"ours, {name}"
        lines.append(f"| {label} | {' / '.join(f'{t:.1f}' for t in times[name])} | {med:.1f} | "
                     f"{med / episodes:.3f} | {ref / med:.2f} ({rounds(times['author'], times[name])}) | "
                     f"{' / '.join(f'{t:.3f}' for t in steady[name])} | "
                     f"{ref_steady / med_steady:.2f} ({rounds(steady['author'], steady[name])}) |")
    return lines


def to_success(args) -> None:
    print("| seed | wall s | episodes to >= 0.90 | episodes/s | test success |")
    print("|---|---|---|---|---|")
    for seed in args.seeds:
        wall, evals = run_ours(["train.stop_at_success=0.9", f"seed={seed}"], None)
        ep, sr, _ = evals[-1]
        print(f"| {seed} | {wall:.1f} | {ep} | {ep / wall:.1f} | {sr:.2f} |", flush=True)
    print(f"\nour defaults + train.stop_at_success=0.9 on FourRooms 15x15, whole process; {describe_machine()}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--author", type=Path, required=True, help="DEST of author-code.sh (holds author/, gsm/, venv/)")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--ours", nargs="+", default=["defaults", "B=1", "B=16"], choices=list(VARIANTS))
    p.add_argument("--to-success", action="store_true", help="time our defaults to test success 0.9 instead")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--json", type=Path, default=None, help="also write the side by side's times to this JSON file")
    args = p.parse_args(argv)
    if not (args.author / "venv/bin/python").exists():
        p.error(f"{args.author} has no venv/bin/python: run ../shared/tools/author-code.sh first")
    (to_success if args.to_success else side_by_side)(args)


if __name__ == "__main__":
    main()
