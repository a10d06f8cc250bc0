"""The epsilon-greedy schedule (thesis Appendix A, Table A.3 and Figure A.1).

One epsilon per training episode drives the low agent's epsilon-greedy actions and the random
"reachable" / "allowed" answers (thesis Section 4.3.3). The thesis gives the schedule only as a
figure; the author's code uses ``eps(ep) = end + (start - end) * decay ** ep`` with start 0.65,
end 0.1, decay 0.9994 (0.65 at episode 0, ~0.40 at 1000, ~0.19 at 3000, ~0.13 at 5000). A
piecewise-linear schedule through given ``(episode, eps)`` points is offered too.
"""
from __future__ import annotations

import bisect
import math
from typing import Sequence

__all__ = ["EpsilonSchedule"]


def _check_prob(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value}")
    return float(value)


class EpsilonSchedule:
    """Epsilon as a function of the training episode.

    Args:
        kind: ``"exponential"`` (``end + (start - end) * decay ** episode``) or ``"linear"``
            (piecewise-linear through ``points``, constant before the first and after the last).
        start, end, decay: parameters of the exponential schedule (``0 < decay <= 1``).
        points: ``[(episode, eps), ...]`` for the linear schedule, episodes strictly increasing.
    """

    KINDS = ("exponential", "linear")

    def __init__(self, kind: str = "exponential", *, start: float = 0.65, end: float = 0.1, decay: float = 0.9994,
                 points: Sequence[Sequence[float]] | None = None):
        if kind not in self.KINDS:
            raise ValueError(f"unknown epsilon schedule kind {kind!r}; choose one of {list(self.KINDS)}")
        self.kind = kind
        if kind == "exponential":
            if points is not None:
                raise ValueError("points are for kind='linear'; the exponential schedule takes start, end, decay")
            self.start, self.end = _check_prob("start", start), _check_prob("end", end)
            if isinstance(decay, bool) or not isinstance(decay, (int, float)) or not 0.0 < decay <= 1.0:
                raise ValueError(f"decay must lie in (0, 1], got {decay!r}")
            self.decay = float(decay)
        else:
            if points is None or len(points) == 0:
                raise ValueError("the linear schedule needs points=[(episode, eps), ...] (at least one)")
            eps_list, ep_list = [], []
            for i, p in enumerate(points):
                if len(p) != 2:
                    raise ValueError(f"point {i} must be (episode, eps), got {p!r}")
                ep, eps = p
                if isinstance(ep, bool) or not isinstance(ep, (int, float)) or not math.isfinite(ep) or ep < 0:
                    raise ValueError(f"point {i}: episode must be a finite number >= 0, got {ep!r}")
                ep_list.append(float(ep))
                eps_list.append(_check_prob(f"point {i} eps", eps))
            if any(b <= a for a, b in zip(ep_list, ep_list[1:])):
                raise ValueError(f"point episodes must be strictly increasing, got {ep_list}")
            self.episodes, self.values = ep_list, eps_list

    def __call__(self, episode) -> float:
        if isinstance(episode, bool) or not isinstance(episode, (int, float)) or not math.isfinite(episode) or episode < 0:
            raise ValueError(f"episode must be a finite number >= 0, got {episode!r}")
        if self.kind == "exponential":
            return self.end + (self.start - self.end) * self.decay ** episode
        eps, vals = self.episodes, self.values
        if episode <= eps[0]:
            return vals[0]
        if episode >= eps[-1]:
            return vals[-1]
        i = bisect.bisect_right(eps, episode)
        w = (episode - eps[i - 1]) / (eps[i] - eps[i - 1])
        return vals[i - 1] + w * (vals[i] - vals[i - 1])

    def __repr__(self) -> str:
        if self.kind == "exponential":
            return f"EpsilonSchedule('exponential', start={self.start}, end={self.end}, decay={self.decay})"
        return f"EpsilonSchedule('linear', points={list(zip(self.episodes, self.values))})"
