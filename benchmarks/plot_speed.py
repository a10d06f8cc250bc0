"""Plot the speed benchmarks: where a training episode's time goes, and the side by side.

Reads the ``--json`` files of ``benchmarks/lrgp_speed.py`` (the phases of a training episode for
each number of parallel episodes B) and, optionally, of ``benchmarks/vs_author.py`` (seconds per
training episode of the author's code and ours, round by round), and draws one figure:

- left, a bar per algorithm and B, stacked by phase (ms per training episode, evaluation
  included), with the author's median steady time per episode as a dashed line when
  ``--vs`` is given;
- right (with ``--vs``), each program's steady seconds per training episode in each round (dots)
  and their median (bar).

    python benchmarks/lrgp_speed.py --json speed.json
    python benchmarks/vs_author.py --author /tmp/author --episodes 300 --rounds 2 --ours defaults B=1 B=16 --json vs.json
    python benchmarks/plot_speed.py --speed speed.json --vs vs.json --out docs/img/speed.png
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LABELS = {"lrgp": "LRGP", "ddqn_her": "DDQN\n+HER"}


def _load(path: Path, benchmark: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise SystemExit(f"error: cannot read {path}: {err}") from None
    if data.get("benchmark") != benchmark:
        raise SystemExit(f"error: {path} is not a {benchmark}.py --json file (benchmark: {data.get('benchmark')!r})")
    return data


def plot(speed: dict, vs: dict | None, out: Path) -> None:
    fig, axes = plt.subplots(1, 2 if vs else 1, figsize=(13 if vs else 7.5, 5), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 2]} if vs else None)
    ax = axes[0, 0]
    rows = speed["rows"]
    names = [f"{LABELS.get(r['algo'], r['algo'])}\nB = {r['B']}" for r in rows]
    bottom = [0.0] * len(rows)
    # the phases as lrgp_speed.py wrote them (every one of them drawn), the updates at the bottom
    phases = sorted(rows[0]["ms_per_episode"], key=lambda k: k != "updates")
    for phase in phases:
        heights = [r["ms_per_episode"][phase] for r in rows]
        ax.bar(names, heights, bottom=bottom, label=phase)
        bottom = [b + h for b, h in zip(bottom, heights)]
    if vs:
        author = statistics.median(vs["steady_s_per_episode"]["author"]) * 1e3
        ax.axhline(author, color="k", ls="--", lw=1)
        ax.text(len(rows) - 0.5, author, f"author's code, B = 1: {author:.0f} ms", ha="right", va="bottom", fontsize=8)
    ax.set_ylabel("ms per training episode")
    ax.set_title(f"{speed['env']}, first {speed['episodes']} episodes, updates {speed['updates']}", fontsize=9)
    ax.legend(fontsize=8, ncol=2)
    ax.tick_params(axis="x", labelsize=8)
    if vs:
        ax = axes[0, 1]
        programs = list(vs["steady_s_per_episode"])
        for i, name in enumerate(programs):
            values = [v * 1e3 for v in vs["steady_s_per_episode"][name]]
            ax.bar(i, statistics.median(values), color="0.6" if name == "author" else "#4c72b0", alpha=0.6)
            ax.plot([i] * len(values), values, "ko", ms=4)
        ax.set_xticks(range(len(programs)),
                      ["author's\ntrain_lrgp.py" if n == "author" else f"ours,\n{n}" for n in programs], fontsize=8)
        ax.set_ylabel("ms per training episode, steady")
        ax.set_title(f"side by side: {vs['episodes']} FourRooms episodes, {vs['rounds']} alternating rounds\n"
                     "(between the first and last evaluation; dots: rounds, bars: medians)", fontsize=9)
    fig.suptitle(f"{speed['machine']}; {speed['date']}", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--speed", type=Path, required=True, help="a benchmarks/lrgp_speed.py --json file")
    p.add_argument("--vs", type=Path, default=None, help="a benchmarks/vs_author.py --json file (side by side)")
    p.add_argument("--out", type=Path, required=True, help="the figure to write (.png)")
    args = p.parse_args(argv)
    plot(_load(args.speed, "lrgp_speed"), _load(args.vs, "vs_author") if args.vs else None, args.out)
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
