"""Wall-clock time per phase (collect, HER, expansion, reachability, updates, evaluation), for the
speed benchmark. Disabled, a phase costs one attribute check."""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

__all__ = ["PhaseTimer"]


class PhaseTimer:
    def __init__(self, enabled: bool = False):
        self.enabled = enabled
        self.totals: dict[str, float] = defaultdict(float)
        self.counts: dict[str, int] = defaultdict(int)

    @contextmanager
    def __call__(self, phase: str):
        if not self.enabled:
            yield
            return
        t = time.perf_counter()
        try:
            yield
        finally:
            self.totals[phase] += time.perf_counter() - t
            self.counts[phase] += 1

    def reset(self):
        self.totals.clear()
        self.counts.clear()
