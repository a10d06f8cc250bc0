"""Progress output for long runs: a one-line bar on a terminal, plain lines otherwise, and the
same lines, time-stamped, appended to the run's ``train.log``."""
from __future__ import annotations

import sys
import time
from datetime import datetime
from pathlib import Path

__all__ = ["Progress"]


class Progress:
    """``update(episode, **metrics)``; ``mode`` "auto" picks "bar" on a tty, else "lines"; "none"
    prints nothing. ``log_file``: a file that receives a line every ``every`` episodes whatever
    the mode (appended: a resumed run continues its log)."""

    def __init__(self, total: int, mode: str = "auto", every: int = 50, stream=None, start_episode: int = 0,
                 log_file: str | Path | None = None):
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "bar" if getattr(self.stream, "isatty", lambda: False)() else "lines"
        self.mode, self.total, self.every = mode, total, max(1, every)
        self.t0, self.start = time.perf_counter(), start_episode
        self._last_line = start_episode
        self.log_file = Path(log_file) if log_file is not None else None

    def log(self, line: str):
        """Append ``line`` to the log file (if any), with the date and time."""
        if self.log_file is not None:
            with open(self.log_file, "a") as f:
                f.write(f"[{datetime.now().isoformat(sep=' ', timespec='seconds')}] {line}\n")

    def update(self, episode: int, **metrics):
        rate = (episode - self.start) / max(time.perf_counter() - self.t0, 1e-9)
        text = " ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items())
        line = f"episode {episode}/{self.total} {rate:.1f} ep/s {text}"
        due = episode - self._last_line >= self.every or episode >= self.total
        if due:
            self._last_line = episode
            self.log(line)
        if self.mode == "bar":
            width = 30
            filled = int(width * episode / max(self.total, 1))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {episode}/{self.total} "
                              f"{rate:.1f} ep/s {text}\033[K")
            self.stream.flush()
        elif self.mode == "lines" and due:
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self):
        if self.mode == "bar":
            self.stream.write("\n")
            self.stream.flush()
