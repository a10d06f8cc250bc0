"""Progress output for long runs: a one-line bar on a terminal, plain lines otherwise."""
from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """``update(episode, **metrics)``; ``mode`` "auto" picks "bar" on a tty, else "lines"."""

    def __init__(self, total: int, mode: str = "auto", every: int = 50, stream=None, start_episode: int = 0):
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "bar" if getattr(self.stream, "isatty", lambda: False)() else "lines"
        self.mode, self.total, self.every = mode, total, max(1, every)
        self.t0, self.start = time.perf_counter(), start_episode
        self._last_line = start_episode

    def update(self, episode: int, **metrics):
        if self.mode == "none":
            return
        rate = (episode - self.start) / max(time.perf_counter() - self.t0, 1e-9)
        text = " ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items())
        if self.mode == "bar":
            width = 30
            filled = int(width * episode / max(self.total, 1))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {episode}/{self.total} "
                              f"{rate:.1f} ep/s {text}\033[K")
            self.stream.flush()
        elif episode - self._last_line >= self.every or episode >= self.total:
            self._last_line = episode
            self.stream.write(f"episode {episode}/{self.total} {rate:.1f} ep/s {text}\n")
            self.stream.flush()

    def close(self):
        if self.mode == "bar":
            self.stream.write("\n")
            self.stream.flush()
