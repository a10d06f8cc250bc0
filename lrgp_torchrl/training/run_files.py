"""The files a training run writes into its run directory (docs/design.md): ``eval.csv`` (one row
per evaluation), ``summary.json`` (the final evaluation and the whole run's totals), and the
torchrl logger's own output (csv, tensorboard or wandb) under ``logs/``."""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

from .checkpoint import save_atomic  # noqa: F401  (re-exported for callers writing run files)
from ..config import missing_logger_package  # its home: config validation (torch-free)
from .metrics import EVAL_COLUMNS

__all__ = ["EvalCSV", "write_summary", "make_logger"]


def _cell(v):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


class EvalCSV:
    """Append-only ``eval.csv``; on resume, rows after the checkpoint's episode are dropped so the
    resumed run writes them again."""

    def __init__(self, path: str | os.PathLike, resume_episode: int | None = None):
        self.path = Path(path)
        if resume_episode is not None and self.path.exists():
            with open(self.path) as f:
                rows = [r for r in csv.DictReader(f) if int(r["episode"]) <= resume_episode]
            self._rewrite(rows)
        elif not self.path.exists() or resume_episode is None:
            self._rewrite([])

    def _rewrite(self, rows):
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=EVAL_COLUMNS)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)

    def append(self, row: dict):
        unknown = set(row) - set(EVAL_COLUMNS)
        if unknown:
            raise KeyError(f"unknown eval.csv columns {sorted(unknown)}")
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=EVAL_COLUMNS).writerow({k: _cell(row.get(k)) for k in EVAL_COLUMNS})
            f.flush()
            os.fsync(f.fileno())

    def rows(self) -> list[dict]:
        with open(self.path) as f:
            return list(csv.DictReader(f))


def write_summary(path: str | os.PathLike, summary: dict) -> None:
    path = Path(path)
    tmp = path.with_suffix(".json.tmp")
    clean = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in summary.items()}
    tmp.write_text(json.dumps(clean, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def make_logger(backend: str, run_dir: str | os.PathLike, name: str, project: str = "lrgp_torchrl", **kwargs):
    """A torchrl logger (``torchrl.record.loggers``) writing under ``<run_dir>/logs``; None for "none"."""
    if backend == "none":
        return None
    from torchrl.record.loggers import get_logger

    log_dir = str(Path(run_dir) / "logs")
    missing = missing_logger_package(backend)
    if missing is not None:
        raise ImportError(missing)
    if backend == "wandb":
        kwargs.setdefault("project", project)
        kwargs.setdefault("offline", True)
    return get_logger(backend, logger_name=log_dir, experiment_name=name, **kwargs)
