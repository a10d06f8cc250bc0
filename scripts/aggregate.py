"""Aggregate training runs: a markdown table per group of runs and a learning-curve plot.

    python scripts/aggregate.py multirun/2026-01-01_12-00-00                 # a sweep directory
    python scripts/aggregate.py outputs/minigrid_empty/lrgp/*seed* --out results.md --plot curve.png
    python scripts/aggregate.py multirun/<dir> --group-by agent.high.algorithm,lrgp.estimator
    python scripts/aggregate.py multirun/<dir> --plot curve.png \\
        --reference /work/shared/reference/author-rerun-fourrooms15.csv --reference-label "author rerun"

Every ``eval.csv`` at or below the given paths is one run (its directory holds the ``config.yaml``
and ``summary.json`` that ``train.py`` wrote next to it). Runs are grouped by the config keys whose
values differ between runs, except ``seed`` and ``resume`` (or by ``--group-by``), so the seeds of
one configuration form one group. Per group the table gives: the number of runs and their seeds,
the training episodes, the final test success rate (mean ± sample std over runs), the first
evaluation episode at which the test success rate reached ``--threshold`` (0.9; mean over the runs
that reached it, with how many did), the area under the test-success curve (the mean over
evaluations, ``summary.json``'s ``success_auc``) and the wall time. The plot shows, per group,
the mean test success rate against the training episode with a band of the spread over runs
(min-max, or ± std), and optionally a reference curve (a CSV with columns ``episode`` and
``success_rate``). ``--metrics`` adds one panel per further ``eval.csv`` column, e.g. the thesis's
Figure 5.8 (subgoals asked per test episode, low-level run success)::

    python scripts/aggregate.py runs/hl4* runs/hl8* --plot f58.png --metrics subgoals_mean,low_success_rate
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Run", "Group", "AggregateError", "find_runs", "load_run", "group_runs", "summarize",
           "markdown_table", "plot_curves", "read_reference", "main"]

#: keys that differ between the seeds of one configuration (never a grouping key by default)
DEFAULT_IGNORE = ("seed", "resume")


class AggregateError(ValueError):
    """Bad input (no runs found, an unreadable file, an unknown key); the message says which."""


@dataclass
class Run:
    """One training run: its directory, flattened config, test-success curve and summary."""

    path: Path
    config: dict
    episode: np.ndarray
    success_rate: np.ndarray
    wall_time_s: np.ndarray
    summary: dict = field(default_factory=dict)
    #: every column of eval.csv (``success_rate`` included) as floats, NaN where empty
    columns: dict = field(default_factory=dict)

    @property
    def seed(self):
        return self.config.get("seed")


@dataclass
class Group:
    label: str
    key: tuple
    runs: list


# --- loading ---------------------------------------------------------------------------------------
def find_runs(paths) -> list[Path]:
    """Directories holding an ``eval.csv``, at or below each of ``paths`` (sorted, unique)."""
    found = set()
    for p in map(Path, paths):
        if not p.exists():
            raise AggregateError(f"{str(p)!r} does not exist")
        if p.is_file():
            if p.name != "eval.csv":
                raise AggregateError(f"{str(p)!r} is a file but not an eval.csv")
            found.add(p.parent.resolve())
            continue
        found.update(c.parent.resolve() for c in p.rglob("eval.csv"))
    if not found:
        raise AggregateError(f"no eval.csv found under {', '.join(map(str, paths))}")
    return sorted(found)


def _flatten(d, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def load_config(path: Path) -> dict:
    """A run's ``config.yaml`` as a flat ``{dotted.key: value}`` dict (interpolations resolved
    where they can be)."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(path)
    try:
        data = OmegaConf.to_container(cfg, resolve=True)
    except Exception:  # an interpolation that needs Hydra's resolvers: compare the raw strings
        data = OmegaConf.to_container(cfg, resolve=False)
    return _flatten(data)


def _float(s) -> float:
    return float(s) if s not in (None, "") else math.nan


def load_run(run_dir) -> Run | None:
    """The run in ``run_dir``; None (with a warning) if its eval.csv has no rows yet."""
    run_dir = Path(run_dir)
    try:
        with open(run_dir / "eval.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as err:
        raise AggregateError(f"cannot read {run_dir / 'eval.csv'}: {err}") from None
    if rows and not {"episode", "success_rate"} <= set(rows[0]):
        raise AggregateError(f"{run_dir / 'eval.csv'} has no 'episode' and 'success_rate' columns")
    rows = [r for r in rows if r.get("success_rate") not in (None, "")]
    if not rows:
        print(f"warning: {run_dir / 'eval.csv'} has no evaluations yet; skipped", file=sys.stderr)
        return None
    config = {}
    if (run_dir / "config.yaml").is_file():
        config = load_config(run_dir / "config.yaml")
    else:
        print(f"warning: {run_dir} has no config.yaml; it is grouped as if its config were empty", file=sys.stderr)
    summary = {}
    if (run_dir / "summary.json").is_file():
        summary = json.loads((run_dir / "summary.json").read_text())
    return Run(path=run_dir, config=config,
               episode=np.array([int(float(r["episode"])) for r in rows]),
               success_rate=np.array([_float(r["success_rate"]) for r in rows]),
               wall_time_s=np.array([_float(r.get("wall_time_s")) for r in rows]),
               summary=summary,
               columns={k: np.array([_float(r.get(k)) for r in rows]) for k in rows[0] if k != "episode"})


# --- grouping --------------------------------------------------------------------------------------
def _partition(runs, key) -> tuple:
    """The partition of the runs that ``key`` induces, as a canonical tuple of group ids."""
    ids, out = {}, []
    for r in runs:
        out.append(ids.setdefault(repr(r.config.get(key)), len(ids)))
    return tuple(out)


def grouping_keys(runs, ignore=DEFAULT_IGNORE) -> list[str]:
    """The config keys whose values differ between runs (except ``ignore``), keeping one key of
    keys that split the runs identically (e.g. ``agent.high.algorithm`` for all the keys that an
    ``agent.high=td3`` override changes): the shortest name."""
    return sorted(_grouping_keys(runs, ignore))


def _grouping_keys(runs, ignore) -> dict[str, list[str]]:
    """{representative key: the other keys that split the runs the same way}."""
    keys = sorted({k for r in runs for k in r.config} - set(ignore), key=lambda k: (k.count("."), len(k), k))
    seen: dict[tuple, str] = {}
    out: dict[str, list[str]] = {}
    for k in keys:
        part = _partition(runs, k)
        if len(set(part)) < 2:
            continue
        if part in seen:
            out[seen[part]].append(k)
        else:
            seen[part] = k
            out[k] = []
    return out


def _value(v) -> str:
    if isinstance(v, tuple):
        return "[" + ",".join(map(str, v)) + "]"
    return str(v)


#: the pseudo-key of ``--group-by`` that groups by run directory name, its seed suffix removed
#: (``lrgp_fourrooms_b16_s0`` -> ``lrgp_fourrooms_b16``): for run sets whose configs are the same,
#: e.g. the same command before and after a code change
RUN_KEY = "run"


def run_set(run: Run) -> str:
    """The name of a run's directory without its ``_s<seed>`` suffix."""
    return re.sub(r"_s\d+$", "", run.path.name)


def group_runs(runs, group_by=None, ignore=DEFAULT_IGNORE) -> list[Group]:
    """Group ``runs`` by ``group_by`` keys, or by :func:`grouping_keys`. A run without a key
    counts as ``None`` for it; a ``group_by`` key that no run has is an error."""
    if group_by:
        unknown = [k for k in group_by if k != RUN_KEY and not any(k in r.config for r in runs)]
        if unknown:
            raise AggregateError(f"--group-by key(s) {unknown} are in no run's config.yaml")
        keys = list(group_by)
    else:
        collapsed = _grouping_keys(runs, ignore)
        keys = sorted(collapsed)
        for k in keys:
            if collapsed[k]:
                print(f"note: grouping by {k}, which splits the runs as {', '.join(sorted(collapsed[k]))} do",
                      file=sys.stderr)
    groups: dict[tuple, list] = {}
    for r in runs:
        groups.setdefault(tuple(run_set(r) if k == RUN_KEY else _value(r.config.get(k)) for k in keys), []).append(r)
    out = []
    for key, members in sorted(groups.items()):
        if keys:
            label = ", ".join(f"{k}={v}" for k, v in zip(keys, key))
        else:
            c = members[0].config
            label = " ".join(str(c[k]) for k in ("algorithm", "env.name") if k in c) or "all runs"
        out.append(Group(label=label, key=key, runs=sorted(members, key=lambda r: (str(r.seed), str(r.path)))))
    return out


# --- statistics ------------------------------------------------------------------------------------
def _mean_std(x):
    x = np.asarray([v for v in x if v is not None and not math.isnan(v)], dtype=float)
    if not x.size:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else 0.0


def first_reaching(run: Run, threshold: float):
    """The first evaluation episode whose test success rate is >= ``threshold`` (None: never)."""
    hit = np.nonzero(run.success_rate >= threshold)[0]
    return int(run.episode[hit[0]]) if hit.size else None


def summarize(group: Group, threshold: float = 0.9) -> dict:
    """The table row of a group (numbers, not strings)."""
    runs = group.runs
    firsts = [first_reaching(r, threshold) for r in runs]
    reached = [f for f in firsts if f is not None]
    wall = [float(r.summary.get("wall_time_s") or r.wall_time_s[-1]) for r in runs]
    auc = [float(r.summary["success_auc"]) if r.summary.get("success_auc") is not None
           else float(np.nanmean(r.success_rate)) for r in runs]
    return {
        "group": group.label, "n": len(runs), "seeds": [r.seed for r in runs],
        "episodes": _mean_std([float(r.episode[-1]) for r in runs]),
        "final_success": _mean_std([float(r.success_rate[-1]) for r in runs]),
        "first_reaching": _mean_std(reached), "n_reached": len(reached),
        "success_auc": _mean_std(auc), "wall_time_s": _mean_std(wall),
    }


def _pm(ms, fmt="{:.3f}") -> str:
    m, s = ms
    if math.isnan(m):
        return "-"
    return f"{fmt.format(m)} ± {fmt.format(s)}"


def _duration(ms) -> str:
    m, s = ms
    if math.isnan(m):
        return "-"
    if m >= 3600:
        return f"{m / 3600:.2f} ± {s / 3600:.2f} h"
    if m >= 120:
        return f"{m / 60:.1f} ± {s / 60:.1f} min"
    return f"{m:.1f} ± {s:.1f} s"


def markdown_table(rows, threshold: float = 0.9) -> str:
    """The rows of :func:`summarize` as a markdown table."""
    t = f"{threshold:g}"
    head = ["group", "n", "seeds", "episodes", "final success", f"first episode ≥ {t}", "success AUC", "wall time"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---", "---:", "---"] + ["---:"] * 5) + "|"]
    for r in rows:
        first = "never" if not r["n_reached"] else f"{r['first_reaching'][0]:.0f}"
        if r["n_reached"] and r["n_reached"] < r["n"]:
            first += f" ({r['n_reached']}/{r['n']} runs)"
        cells = [r["group"].replace("|", "\\|"), str(r["n"]), ",".join(map(str, r["seeds"])),
                 f"{r['episodes'][0]:.0f}", _pm(r["final_success"]), first, _pm(r["success_auc"]),
                 _duration(r["wall_time_s"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# --- plotting --------------------------------------------------------------------------------------
def _values(run: Run, metric: str) -> np.ndarray:
    if metric == "success_rate":
        return run.success_rate
    if metric not in run.columns:
        known = ", ".join(k for k in run.columns if k != "success_rate")
        raise AggregateError(f"{run.path / 'eval.csv'} has no column {metric!r} (it has: {known})")
    return run.columns[metric]


def curve(group: Group, band: str = "minmax", metric: str = "success_rate"):
    """``(episodes, mean, low, high)`` of a group's curves of ``metric`` (an ``eval.csv`` column;
    default the test success rate), on the union of their evaluation episodes up to the shortest
    run's last one (curves interpolated linearly; evaluations where a run has no value, e.g. the
    mean subgoals of successful episodes when none succeeded, are left out of its curve)."""
    last = min(int(r.episode[-1]) for r in group.runs)
    grid = np.unique(np.concatenate([r.episode[r.episode <= last] for r in group.runs]))
    ys = []
    for r in group.runs:
        y = _values(r, metric)
        ok = np.isfinite(y)
        ys.append(np.interp(grid, r.episode[ok], y[ok]) if ok.any() else np.full(grid.shape, np.nan))
    ys = np.stack(ys)
    mean = ys.mean(0)
    lo_clip, hi_clip = (0, 1) if metric.endswith("_rate") else (-np.inf, np.inf)
    if band == "std":
        sd = ys.std(0, ddof=1) if len(ys) > 1 else np.zeros_like(mean)
        return grid, mean, np.clip(mean - sd, lo_clip, hi_clip), np.clip(mean + sd, lo_clip, hi_clip)
    return grid, mean, ys.min(0), ys.max(0)


def read_reference(path):
    """A reference curve: ``(episode, success_rate)`` arrays from a CSV with those columns."""
    path = Path(path)
    if not path.is_file():
        raise AggregateError(f"reference {str(path)!r} does not exist")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"episode", "success_rate"} <= set(rows[0]):
        raise AggregateError(f"reference {str(path)!r} needs columns 'episode' and 'success_rate'")
    rows = [r for r in rows if r["success_rate"] not in ("", None)]
    return np.array([float(r["episode"]) for r in rows]), np.array([float(r["success_rate"]) for r in rows])


def plot_curves(groups, path=None, band: str = "minmax", reference=None, reference_label: str = "reference",
                title: str | None = None, metrics=()):
    """Mean test success rate per group with its spread band, and an optional reference
    ``(episode, success_rate)`` curve; one more panel (three to a row) per name in ``metrics``
    (``eval.csv`` columns, e.g. ``subgoals_mean``); saved to ``path`` if given. Returns the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if band not in ("minmax", "std"):
        raise AggregateError(f"band must be 'minmax' or 'std', got {band!r}")
    panels = ["success_rate", *[m for m in metrics if m != "success_rate"]]
    for m in panels[1:]:  # unknown columns fail before anything is drawn
        for g in groups:
            for r in g.runs:
                _values(r, m)
    ncols = min(3, len(panels))
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(7 if len(panels) == 1 else 4.6 * ncols, 4.2 * nrows),
                             squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, metric in zip(axes.flat, panels):
        for g in groups:
            x, mean, lo, hi = curve(g, band, metric)
            (line,) = ax.plot(x, mean, label=f"{g.label} (n={len(g.runs)})")
            if len(g.runs) > 1:
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
        if reference is not None and metric == "success_rate":
            rx, ry = reference
            ax.plot(rx, ry, color="black", linestyle="--", label=reference_label)
        ax.set_xlabel("training episode")
        ax.set_ylabel("test success rate" if metric == "success_rate" else metric)
        if metric.endswith("_rate"):
            ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    spread = "min-max" if band == "minmax" else "± std"
    text = title or f"test success rate (mean, {spread} band over runs)"
    if len(panels) == 1:
        axes[0, 0].set_title(text, fontsize=10)
    else:
        fig.suptitle(text, fontsize=10)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


# --- command line ----------------------------------------------------------------------------------
def _keys(s: str | None):
    return [k.strip() for k in s.split(",") if k.strip()] if s else None


def _parser():
    p = argparse.ArgumentParser(description="Aggregate train.py runs into a markdown table and a learning-curve plot.")
    p.add_argument("paths", nargs="+", help="run directories or directories above them (e.g. a multirun dir)")
    p.add_argument("--out", help="write the markdown table here (it is printed either way)")
    p.add_argument("--plot", help="write the learning-curve plot here (PNG, PDF, SVG by extension)")
    p.add_argument("--group-by", help="comma-separated config keys to group by (default: the keys that differ, "
                                      "except seed); 'run' groups by run directory name without its _s<seed> "
                                      "suffix (for runs of the same config made with different code)")
    p.add_argument("--ignore", help="comma-separated config keys never to group by (besides seed and resume)")
    p.add_argument("--threshold", type=float, default=0.9, help="success rate for 'first episode ≥' (default 0.9)")
    p.add_argument("--band", choices=("minmax", "std"), default="minmax", help="spread band of the plot")
    p.add_argument("--reference", help="CSV with columns episode,success_rate to overlay on the plot")
    p.add_argument("--reference-label", default=None, help="legend label of --reference (default: its file name)")
    p.add_argument("--title", default=None, help="plot title")
    p.add_argument("--metrics", help="comma-separated eval.csv columns to plot in panels beside the success "
                                     "rate (e.g. subgoals_mean,low_success_rate)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if not 0.0 <= args.threshold <= 1.0:
            raise AggregateError(f"--threshold must be in [0, 1], got {args.threshold}")
        if args.metrics and not args.plot:
            raise AggregateError("--metrics adds plot panels: give --plot too")
        reference = read_reference(args.reference) if args.reference else None
        runs = [r for r in map(load_run, find_runs(args.paths)) if r is not None]
        if not runs:
            raise AggregateError("no run has any evaluation yet")
        ignore = DEFAULT_IGNORE + tuple(_keys(args.ignore) or ())
        groups = group_runs(runs, _keys(args.group_by), ignore)
        rows = [summarize(g, args.threshold) for g in groups]
        table = markdown_table(rows, args.threshold)
        print(table, end="")
        if args.out:
            Path(args.out).write_text(table)
            print(f"wrote {args.out} ({len(runs)} runs in {len(groups)} groups)")
        if args.plot:
            label = args.reference_label or (Path(args.reference).stem if args.reference else "reference")
            plot_curves(groups, args.plot, args.band, reference, label, args.title, _keys(args.metrics) or ())
            print(f"wrote {args.plot}")
    except AggregateError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
