"""Progress output for long runs: a tqdm bar on a terminal (episodes, elapsed and remaining
time, episodes/s and the latest metrics), plain lines otherwise, and the same lines,
time-stamped, appended to the run's ``train.log``."""
from __future__ import annotations

import sys
import time
from collections import deque
from datetime import datetime
from pathlib import Path

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``h:mm:ss`` (or ``m:ss`` under an hour), ``?`` when unknown."""
    if seconds != seconds or seconds == float("inf") or seconds < 0:
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """``update(episode, **metrics)``; ``mode`` "auto" picks "bar" on a tty, else "lines"; "none"
    prints nothing. ``log_file``: a file that receives a line every ``every`` episodes whatever
    the mode (appended: a resumed run continues its log). Each line gives this process's episodes
    per second and elapsed time, and the time left at the rate over its last ``eta_window``
    intervals between lines (from the start, until there are that many): a run's rate changes
    (the first updates may compile for a while, episodes shorten as the agent learns), so the
    recent rate predicts the rest better than the average (the bar's estimate is tqdm's, smoothed
    likewise)."""

    def __init__(self, total: int, mode: str = "auto", every: int = 50, stream=None, start_episode: int = 0,
                 log_file: str | Path | None = None, eta_window: int = 4):
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "bar" if getattr(self.stream, "isatty", lambda: False)() else "lines"
        self.mode, self.total, self.every = mode, total, max(1, every)
        self.t0, self.start = time.perf_counter(), start_episode
        self._last_line = start_episode
        #: (time, episode) of the start and of the last lines, for the time left
        self._recent = deque([(self.t0, start_episode)], maxlen=max(1, eta_window))
        self.log_file = Path(log_file) if log_file is not None else None
        self._bar = None
        self._redirect = None
        if self.mode == "bar":
            # tqdm: the standard bar (elapsed, remaining, rate), one line redrawn in place
            from tqdm.auto import tqdm
            from tqdm.contrib.logging import logging_redirect_tqdm

            self._bar = tqdm(total=total, initial=start_episode, file=self.stream, unit="ep", dynamic_ncols=True,
                             smoothing=0.05)
            # console log lines while the bar is up (the first build of the compiled updates says so)
            # print above it, not into its line; close() restores the handlers
            self._redirect = logging_redirect_tqdm(tqdm_class=tqdm)
            self._redirect.__enter__()

    def log(self, line: str):
        """Append ``line`` to the log file (if any), with the date and time."""
        if self.log_file is not None:
            with open(self.log_file, "a") as f:
                f.write(f"[{datetime.now().isoformat(sep=' ', timespec='seconds')}] {line}\n")

    def update(self, episode: int, **metrics):
        now = time.perf_counter()
        elapsed = now - self.t0
        rate = (episode - self.start) / max(elapsed, 1e-9)
        due = episode - self._last_line >= self.every or episode >= self.total
        t_old, episode_old = self._recent[0]
        recent_rate = (episode - episode_old) / max(now - t_old, 1e-9)
        # (B > 1 may end a few episodes past the total in its last tick: nothing is left then)
        left = max(self.total - episode, 0) / recent_rate if episode > episode_old else float("nan")
        text = " ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items())
        line = (f"episode {episode}/{self.total} {rate:.1f} ep/s elapsed {format_duration(elapsed)} "
                f"left {format_duration(left)} {text}")
        if due:
            self._last_line = episode
            self._recent.append((now, episode))
            self.log(line)
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(episode - self._bar.n)
        elif self.mode == "lines" and due:
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self):
        if self._redirect is not None:
            self._redirect.__exit__(None, None, None)
            self._redirect = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None
