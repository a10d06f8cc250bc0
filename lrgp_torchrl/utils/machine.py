"""The machine a run or benchmark is on: one line naming it (CPU model, cores, torch build), so that
every printed table says which hardware its numbers belong to (the project's sessions have run on
more than one CPU model, and speed numbers from different ones do not compare: docs/speed.md), and
the cores a process may use, which ``threads=0`` gives torch.

Torch-free at import (torch is imported where it is used), so that config validation can count
cores before torch is loaded."""
from __future__ import annotations

import logging
import math
import os
import platform
from pathlib import Path

__all__ = ["cpu_model", "cpu_id", "describe_machine", "cgroup_cpu_limit", "usable_cores", "auto_threads", "set_torch_threads"]

_log = logging.getLogger(__name__)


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


def cpu_id(cpuinfo: str | None = None) -> str | None:
    """The x86 CPU's family, model and stepping from ``/proc/cpuinfo`` (or the text ``cpuinfo``),
    e.g. ``"family 23 model 49 stepping 0"``; None where they cannot be read (another OS or
    architecture).

    The model name alone does not tell CPUs apart: a virtual machine may report only ``"AMD
    EPYC"`` for a Zen 2 (family 23, model 49) and a Zen 5 (family 26, model 2) alike, whose speeds
    differ by a third on this project's runs (docs/speed.md, "At a glance")."""
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as f:
                cpuinfo = f.read(1 << 16)
        except OSError:
            return None
    fields = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            break  # the first processor's block
        key, _, value = line.partition(":")
        fields[key.strip().lower()] = value.strip()
    if "cpu family" not in fields or "model" not in fields:
        return None
    out = f"family {fields['cpu family']} model {fields['model']}"
    return out + (f" stepping {fields['stepping']}" if "stepping" in fields else "")


def describe_machine() -> str:
    """E.g. ``"AMD EPYC (family 23 model 49 stepping 0, torch's CPU kernels AVX2), 2 cores, torch
    2.13.0+cpu"`` (plus the GPU's name where CUDA is available); ``"64 cores (2 usable)"`` where
    the affinity mask or a cgroup quota leaves the process fewer. The vector instruction set is the
    one torch's CPU kernels dispatch to (``torch.backends.cpu.get_cpu_capability()``)."""
    import torch

    cores, usable = os.cpu_count(), usable_cores()
    ident = [i for i in (cpu_id(), f"torch's CPU kernels {torch.backends.cpu.get_cpu_capability()}") if i]
    parts = [f"{cpu_model()} ({', '.join(ident)})",
             f"{cores} cores" + (f" ({usable} usable)" if cores and usable < cores else ""), f"torch {torch.__version__}"]
    if torch.cuda.is_available():
        parts.append(f"GPU {torch.cuda.get_device_name(0)}")
    return ", ".join(parts)


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except (OSError, ValueError):
        return None


def _quota_cores(quota: str | None, period: str | None) -> float | None:
    try:
        q, p = float(quota), float(period)
    except (TypeError, ValueError):  # absent, or "max": no quota
        return None
    return q / p if q > 0 and p > 0 else None


def cgroup_cpu_limit(root: str | Path = "/sys/fs/cgroup", proc_cgroup: str | None = None) -> int | None:
    """The cores a cgroup CPU quota allows this process (a container's ``--cpus``, a Kubernetes or
    SLURM CPU limit), rounded up; None where no quota is set or none can be read.

    A quota does not show in the CPU affinity mask: a container limited to 2 CPUs on a 64-core host
    still sees 64, and 64 torch threads contending for 2 cores' time run several times slower
    (docs/speed.md, "Threads and the cores a run has"). Reads cgroup v2's ``cpu.max`` and v1's
    ``cpu.cfs_quota_us`` / ``cpu.cfs_period_us`` along the process's cgroup path (from
    ``/proc/self/cgroup``, or ``proc_cgroup``) up to the hierarchy's root, and takes the smallest.
    Python's ``os.cpu_count`` and torch's default thread count do not look at quotas."""
    root = Path(root)
    if proc_cgroup is None:
        proc_cgroup = _read(Path("/proc/self/cgroup")) or ""
    limits = []
    for line in proc_cgroup.splitlines():
        parts = line.strip().split(":", 2)
        if len(parts) != 3:
            continue
        _, controllers, path = parts
        rel = Path(path.lstrip("/"))
        chain = [rel, *rel.parents] if str(rel) not in ("", ".") else [Path(".")]
        if controllers == "":  # cgroup v2 (pure: at root; hybrid: at root/unified)
            for mount in (root, root / "unified"):
                for d in chain:
                    value = _read(mount / d / "cpu.max")
                    if value:
                        limits.append(_quota_cores(*(value.split() + [None])[:2]))
        elif "cpu" in controllers.split(","):
            for name in ("cpu", "cpu,cpuacct", "cpuacct,cpu"):
                for d in chain:
                    base = root / name / d
                    limits.append(_quota_cores(_read(base / "cpu.cfs_quota_us"), _read(base / "cpu.cfs_period_us")))
    limits = [x for x in limits if x is not None]
    return max(1, math.ceil(min(limits) - 1e-9)) if limits else None


def usable_cores() -> int:
    """The CPU cores this process may use: its affinity mask where the OS has one (a container's
    or a cluster job's share, not the whole machine's), capped by a cgroup CPU quota
    (:func:`cgroup_cpu_limit`)."""
    try:
        n = max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        n = max(1, os.cpu_count() or 1)
    limit = cgroup_cpu_limit()
    return min(n, limit) if limit is not None else n


def auto_threads(jobs_side_by_side: int = 1) -> int:
    """Torch intra-op threads for one run (``threads=0``): its share of the usable cores when
    ``jobs_side_by_side`` runs share them (a joblib sweep), at least one."""
    return max(1, usable_cores() // max(1, int(jobs_side_by_side)))


_warned: set = set()


def set_torch_threads(requested: int, jobs_side_by_side: int = 1) -> int:
    """Set torch's intra-op threads to ``requested``, or with 0 (the ``threads`` config's auto) to
    :func:`auto_threads`; returns the number set. The one place ``threads=0`` is resolved. More
    threads than :func:`usable_cores` (over all ``jobs_side_by_side`` jobs) are set as asked, with a
    warning (once per number): they contend for the cores (4 threads on 2 cores: a FourRooms episode
    1.8x slower, docs/speed.md)."""
    import torch

    jobs = max(1, int(jobs_side_by_side))
    n = int(requested) or auto_threads(jobs)
    cores = usable_cores()
    if n * jobs > cores and (n, jobs) not in _warned:
        _warned.add((n, jobs))
        each = f" in each of {jobs} jobs side by side" if jobs > 1 else ""
        _log.warning("threads=%d%s is more than the %d core(s) this process may use: torch's threads will contend "
                     "for them and run slower (threads=0 picks %d)", n, each, cores, auto_threads(jobs))
    torch.set_num_threads(n)
    return n
