"""One line naming the machine a benchmark ran on (CPU model, cores, torch build), so that every
printed table says which hardware its numbers belong to: the project's sessions have run on more
than one CPU model, and speed numbers from different ones do not compare (docs/speed.md)."""
from __future__ import annotations

import os
import platform

import torch

__all__ = ["cpu_model", "describe_machine", "usable_cores", "auto_threads", "set_torch_threads"]


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def describe_machine() -> str:
    """E.g. ``"AMD EPYC, 2 cores, torch 2.13.0+cpu"`` (plus the GPU's name where CUDA is available)."""
    parts = [cpu_model(), f"{os.cpu_count()} cores", f"torch {torch.__version__}"]
    if torch.cuda.is_available():
        parts.append(f"GPU {torch.cuda.get_device_name(0)}")
    return ", ".join(parts)


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask where the OS has one: a container's
    or a cluster job's share, not the whole machine's)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def auto_threads(jobs_side_by_side: int = 1) -> int:
    """Torch intra-op threads for one run (``threads=0``): its share of the usable cores when
    ``jobs_side_by_side`` runs share them (a joblib sweep), at least one."""
    return max(1, usable_cores() // max(1, int(jobs_side_by_side)))


def set_torch_threads(requested: int, jobs_side_by_side: int = 1) -> int:
    """Set torch's intra-op threads to ``requested``, or with 0 (the ``threads`` config's auto) to
    :func:`auto_threads`; returns the number set. The one place ``threads=0`` is resolved."""
    n = int(requested) or auto_threads(jobs_side_by_side)
    torch.set_num_threads(n)
    return n
