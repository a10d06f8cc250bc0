"""Input checks shared by the data functions."""
from __future__ import annotations

import torch


def check_counts(name: str, counts, n_rows: int, max_value: int, device) -> torch.Tensor:
    """``counts`` as an integer tensor of shape ``[n_rows]`` with values in ``0..max_value``
    (runs per episode, steps per run), or a clear error naming ``name``."""
    counts = torch.as_tensor(counts, device=device)
    if counts.shape != (n_rows,):
        raise ValueError(f"{name} must have shape [{n_rows}], got {tuple(counts.shape)}")
    if counts.is_floating_point() or counts.dtype == torch.bool:
        raise TypeError(f"{name} must be an integer tensor, got {counts.dtype}")
    if n_rows and (counts.min() < 0 or counts.max() > max_value):
        raise ValueError(f"{name} must lie in 0..{max_value} (L - 1), got {counts.tolist()}")
    return counts
