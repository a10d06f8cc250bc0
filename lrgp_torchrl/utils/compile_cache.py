"""Compiled updates kept on disk, so that a later run skips dynamo's tracing (docs/speed.md, "Side
by side with the author's code (2026-12-18, morning)": measured start-up and fallbacks).

``torch.compile`` traces a function with dynamo on its first call in every process, even when
inductor's cache already holds the kernels; for the two levels' fused updates that tracing is a
few seconds of every run's start-up on the 2-core machine. ``torch.compile(fn).aot_compile(example)``
(torch 2.13, marked experimental there) returns a compiled function that can be saved and loaded
without tracing, and whose guards still check every call's inputs (shapes, dtypes, the plain values
it specialised on). :func:`load_or_build` keeps one file per function, argument signature, torch
build, CPU and torch thread count under :func:`cache_dir` and returns None whenever anything fails, so that the caller
falls back to the ordinary ``torch.compile`` path: a run never depends on this cache.

Loading one also spares inductor's vector-ISA probe where a probe on this machine already
passed (:func:`_trust_probed_vec_isa`: 0.45 s of each process's start-up).

Only for pure functions of tensors and plain values, defined at module level (no modules or
closures among their inputs): the fused DDQN and SAC arithmetic of
:mod:`lrgp_torchrl.modules.fused`. Switch it off, or move it, with the environment variable
``LRGP_TORCHRL_COMPILE_CACHE`` (``0``, or a directory).
"""
from __future__ import annotations

import hashlib
import inspect
import logging
import os
import platform
import shutil
import sys
from pathlib import Path
from typing import Callable

import torch

__all__ = ["ENV", "cache_dir", "signature", "load_or_build"]

_log = logging.getLogger(__name__)

#: the environment variable that moves the cache (a directory) or switches it off (0, off, false, no)
ENV = "LRGP_TORCHRL_COMPILE_CACHE"


def cache_dir() -> Path | None:
    """Where compiled functions are kept: ``$LRGP_TORCHRL_COMPILE_CACHE``, else a folder in
    inductor's cache directory (which holds the kernels they use); None if switched off."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() in ("0", "off", "false", "no"):
        return None
    if value:
        return Path(value)
    from torch._inductor.runtime.cache_dir_utils import cache_dir as inductor_cache_dir

    return Path(inductor_cache_dir()) / "lrgp_torchrl_aot"


def signature(value):
    """What compiled code may specialise on in a (nested) argument: tensors' shape, strides, dtype,
    device and ``requires_grad``, and plain values; raises TypeError for anything else."""
    if isinstance(value, torch.Tensor):
        return ("tensor", tuple(value.shape), value.stride(), str(value.dtype), str(value.device), value.requires_grad)
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, tuple(signature(v) for v in value))
    if value is None or isinstance(value, (bool, int, float, str)):
        return (type(value).__name__, repr(value))
    raise TypeError(f"compile_cache: cannot key an argument of type {type(value).__name__}")


def _key(fn: Callable, compile_kwargs: dict, args: tuple) -> str:
    source = hashlib.sha256(Path(inspect.getsourcefile(fn)).read_bytes()).hexdigest()
    # torch's intra-op thread count too: the compiled function's guards check it (inductor builds
    # its CPU kernels for the number of threads), so a function stored at 2 threads refuses every
    # call at 1 and the run falls back to tracing it again (docs/speed.md, "Threads and the cores a
    # run has")
    parts = (fn.__module__, fn.__qualname__, source, torch.__version__, sys.version_info[:2], platform.machine(),
             torch.backends.cpu.get_cpu_capability(), torch.get_num_threads(), repr(sorted(compile_kwargs.items())),
             signature(args))
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]


# --- inductor's vector-ISA probe -----------------------------------------------------------------
# Loading a stored compiled function makes inductor pick the CPU's vector instruction set
# (torch._inductor.cpu_vec_isa.valid_vec_isa_list): for each ISA the CPU's flags report, it builds a
# small test kernel and loads it in a child Python, 0.45 s of every process's start-up on the 2-core
# AMD EPYC (docs/speed.md, "Threads and the cores a run has"). Its answer depends only on the CPU's
# flags, the compiler and the torch build: once a probe on this machine found every ISA the flags
# report buildable, a later process with the same flags, compiler binary and torch trusts the flags
# (inductor's own ``cpp.vec_isa_ok`` switch, TORCHINDUCTOR_VEC_ISA_OK) and picks the same ISA
# without the probe. Where the probe rejected one, or anything here fails, the probe runs as usual.
def _isa_key() -> str | None:
    """What the probe's answer depends on: the CPU's flags, the compiler binary, torch's build."""
    if platform.machine() not in ("x86_64", "AMD64") or not sys.platform.startswith("linux"):
        return None
    from torch._inductor import config
    from torch._inductor.cpp_builder import get_cpp_compiler

    compiler = shutil.which(get_cpp_compiler())
    if compiler is None:
        return None
    real = os.path.realpath(compiler)
    st = os.stat(real)
    with open("/proc/cpuinfo") as f:
        flags = next((line for line in f if line.startswith("flags")), "")
    parts = (torch.__version__, real, st.st_size, st.st_mtime_ns, flags, os.environ.get("ATEN_CPU_CAPABILITY"),
             config.cpp.simdlen, os.environ.get("CXXFLAGS"))
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]


def _flag_isas(cpu_vec_isa) -> list[str]:
    """The ISAs the CPU's flags report (what inductor's probe then tries to build)."""
    flags = cpu_vec_isa.x86_isa_checker()
    return [str(isa) for isa in cpu_vec_isa.supported_vec_isa_list if all(f in flags for f in str(isa).split())]


def _trust_probed_vec_isa(directory: Path) -> Path | None:
    """Set inductor's ``cpp.vec_isa_ok`` where an earlier probe with this key passed; returns the
    key's file (None: nothing to remember, or the user set the switch)."""
    try:
        from torch._inductor import config

        if config.cpp.vec_isa_ok is not None:  # the user's choice (TORCHINDUCTOR_VEC_ISA_OK)
            return None
        key = _isa_key()
        if key is None:
            return None
        path = directory / f"vec_isa-{key}.ok"
        if path.exists():
            config.cpp.vec_isa_ok = True
            return None
        return path
    except Exception as err:  # noqa: BLE001  (internals moved: probe as usual)
        _log.debug("compile cache: vector-ISA key unavailable (%s: %s)", type(err).__name__, err)
        return None


def _remember_vec_isa(path: Path | None) -> None:
    """After inductor's probe ran in this process: remember that it passed for every ISA the flags report."""
    if path is None:
        return
    try:
        from torch._inductor import cpu_vec_isa

        probed = [str(isa) for isa in cpu_vec_isa.valid_vec_isa_list()]
        if probed and probed == _flag_isas(cpu_vec_isa):
            directory = path.parent
            directory.mkdir(parents=True, exist_ok=True)
            tmp = directory / f".{path.name}.{os.getpid()}.tmp"
            tmp.write_text(",".join(probed))
            os.replace(tmp, path)
    except Exception as err:  # noqa: BLE001
        _log.debug("compile cache: vector-ISA probe not remembered (%s: %s)", type(err).__name__, err)


def load_or_build(fn: Callable, compile_kwargs: dict, args: tuple) -> Callable | None:
    """``torch.compile(fn, **compile_kwargs)`` for calls like ``fn(*args)``, loaded from
    :func:`cache_dir` if it is there, else built with ``aot_compile`` and stored (atomically: a
    run killed meanwhile leaves no partial file). None if the cache is off or building fails
    (logged at debug level): the caller then compiles as usual. The result raises RuntimeError
    on a call whose inputs its guards do not accept."""
    directory = cache_dir()
    if directory is None:
        return None
    try:
        path = directory / f"{fn.__name__}-{_key(fn, compile_kwargs, args)}.bin"
    except Exception as err:  # noqa: BLE001  (an argument it cannot key: compile as usual)
        _log.debug("compile cache: no key for %s (%s)", fn.__qualname__, err)
        return None
    isa_verdict = _trust_probed_vec_isa(directory)
    if path.exists():
        try:
            with open(path, "rb") as fh:
                loaded = torch.compiler.load_compiled_function(fh)
            _log.debug("compile cache: loaded %s", path)
            _remember_vec_isa(isa_verdict)
            return loaded
        except Exception as err:  # noqa: BLE001  (a file of another build, a missing kernel: build anew)
            _log.debug("compile cache: could not load %s (%s: %s); building it anew", path, type(err).__name__, err)
    # INFO (shown by train.py's logging): the build is a pause of seconds to a minute before the
    # first update, once per machine, torch build and code version; say so rather than look stuck
    _log.info("compiling %s with torch.compile (once per machine and code version: later runs load it from "
              "%s; agent.*.compile=false runs eagerly instead)", fn.__name__, directory)
    try:
        built = torch.compile(fn, **compile_kwargs).aot_compile((args, {}))
    except Exception as err:  # noqa: BLE001  (no aot_compile, an unsupported function: compile as usual)
        _log.debug("compile cache: aot_compile of %s failed (%s: %s)", fn.__qualname__, type(err).__name__, err)
        return None
    _remember_vec_isa(isa_verdict)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        built.save_compiled_function(str(path))
        _log.debug("compile cache: stored %s", path)
    except Exception as err:  # noqa: BLE001  (unwritable directory, unpicklable guard: use it unstored)
        _log.debug("compile cache: could not store %s (%s: %s)", path, type(err).__name__, err)
    return built
