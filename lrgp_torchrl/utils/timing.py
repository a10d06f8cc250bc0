"""Wall-clock time per phase (collect, HER, expansion, reachability, updates, evaluation), for the
speed benchmark. Disabled, a phase costs one attribute check."""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager, nullcontext

__all__ = ["PhaseTimer"]

_NO_TIMING = nullcontext()


class PhaseTimer:
    def __init__(self, enabled: bool = False):
        self.enabled = enabled
        self.totals: dict[str, float] = defaultdict(float)
        self.counts: dict[str, int] = defaultdict(int)

    def __call__(self, phase: str):
        """A context that adds its wall time to ``phase``; disabled, one shared no-op context (the
        collector enters a few per tick: a generator-based context each time cost a few us)."""
        return self._timed(phase) if self.enabled else _NO_TIMING

    @contextmanager
    def _timed(self, phase: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.totals[phase] += time.perf_counter() - t
            self.counts[phase] += 1

    def reset(self):
        self.totals.clear()
        self.counts.clear()
