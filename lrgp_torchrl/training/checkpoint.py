"""Atomic checkpoints: nothing a run wrote is lost on a crash.

A checkpoint is one ``torch.save`` file written to a temporary name in the same directory, flushed
and fsynced, then renamed over the target (``os.replace`` is atomic on POSIX), so a reader sees
either the previous checkpoint or the new one, never half of one.
"""
from __future__ import annotations

import copy
import os
import random
import tempfile
from pathlib import Path

import numpy as np
import torch

__all__ = ["save_atomic", "load_checkpoint", "rng_state", "set_rng_state", "latest_checkpoint",
           "buffer_state_dict", "load_buffer_state_dict"]


def save_atomic(obj, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path: str | os.PathLike, map_location="cpu"):
    return torch.load(path, map_location=map_location, weights_only=False)


def latest_checkpoint(run_dir: str | os.PathLike) -> Path:
    """``<run_dir>/checkpoints/last.pt``, with a clear error if it is missing."""
    path = Path(run_dir) / "checkpoints" / "last.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint to resume at {path}")
    return path


def rng_state() -> dict:
    """Every global RNG a run draws from (torch, numpy, random)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "random": random.getstate()}


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["random"])


def _map_leaves(d: dict, fn) -> dict:
    """``fn`` applied to the leaves of a nested state dict; each level keeps its type and
    attributes (TensorDict's state dicts keep their batch size in ``_metadata``)."""
    out = copy.copy(d)
    for k, v in d.items():
        out[k] = _map_leaves(v, fn) if isinstance(v, dict) else fn(v)
    return out


def buffer_state_dict(buffer) -> dict:
    """A TorchRL ``ReplayBuffer``'s ``state_dict`` with its ``LazyTensorStorage`` cut to the
    filled part: the storage is allocated at full capacity on its first write (5e5 + 1e6
    transitions, about 90 MB, whatever the run's length), and only the first ``len`` rows hold
    data until the buffer wraps. :func:`load_buffer_state_dict` pads it back."""
    state = buffer.state_dict()
    storage = state.get("_storage", {})
    data, n = storage.get("_storage"), storage.get("_len")
    capacity = getattr(buffer.storage, "max_size", None)
    if isinstance(data, dict) and isinstance(n, int) and capacity is not None and n < capacity:
        storage["_storage"] = _map_leaves(data, lambda t: t[:n].clone() if torch.is_tensor(t) else t)
        storage["_cut_from"] = capacity
    return state


def load_buffer_state_dict(buffer, state: dict) -> None:
    """Load a state written by :func:`buffer_state_dict` (or a plain ``state_dict``); ``state``
    itself is left as it is."""
    storage = state.get("_storage", {})
    capacity = storage.get("_cut_from") if isinstance(storage, dict) else None
    if capacity is not None:
        state, storage = copy.copy(state), copy.copy(storage)
        state["_storage"] = storage
        del storage["_cut_from"]
        def pad(t):
            if not torch.is_tensor(t):
                return t
            full = torch.zeros((capacity, *t.shape[1:]), dtype=t.dtype, device=t.device)
            full[: t.shape[0]] = t
            return full

        storage["_storage"] = _map_leaves(storage["_storage"], pad)
    buffer.load_state_dict(state)
