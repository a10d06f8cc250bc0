"""The replay buffers' storage and draws: TorchRL's ``LazyTensorStorage`` with a cheaper read of a
sampled batch, and several updates' batches drawn at once (no thesis section: this is the cost of
drawing the replay batches of Sections 2.3 and 4.3; docs/speed.md, "Cheaper replay batches" and
"Replay batches drawn at once", has the measurements).

Each training episode draws ten replay batches (five per level). A stock ``LazyTensorStorage.get``
of the sampler's index tensor first slices the storage's TensorDict to its filled length (while the
buffer is not full), then indexes that slice; both go through TensorDict's generic indexing, one
leaf at a time. For the low level's twelve leaves that machinery costs more than the gathers
themselves.
"""
from __future__ import annotations

import warnings

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler

__all__ = ["GatherTensorStorage", "has_own_generator", "sample_batches"]


def _gather(td: TensorDict, index: torch.Tensor) -> TensorDict | None:
    """``td[index]`` for a plain TensorDict of tensors (nested plain TensorDicts allowed), one
    ``index_select`` per leaf; None for anything else (the caller then takes the stock path)."""
    out = {}
    for key, value in td.items():
        if isinstance(value, torch.Tensor):
            out[key] = value.index_select(0, index)
        elif type(value) is TensorDict:
            value = _gather(value, index)
            if value is None:
                return None
            out[key] = value
        else:  # non-tensor data, a tensorclass, a lazy stack: TensorDict's own indexing knows them
            return None
    # the leaves are already checked tensors of the right leading size: skip the constructor's checks
    return TensorDict._new_unsafe(out, batch_size=index.shape, device=td.device)


class GatherTensorStorage(LazyTensorStorage):
    """``LazyTensorStorage`` whose read of a 1-D integer index tensor (what the samplers of a 1-D
    storage draw, ``RandomSampler`` among them) gathers each leaf with one ``index_select`` into a
    new TensorDict: the same batch as the stock ``get`` (``tests/test_storage.py``), in about half
    the time for a batch of 256 (0.36 -> 0.17 ms per ``ReplayBuffer.sample`` of the low level's
    twelve leaves on the 2-core AMD EPYC).

    Every other read takes the stock path: an int, a slice, a bool mask, a multi-dimensional storage
    or index, leaves that are not plain tensors, and an index with an entry outside ``[0, len)``
    (which the stock path wraps, if negative, or refuses with an ``IndexError``, as before). Its
    ``state_dict`` is the stock one: checkpoints load into either class.
    """

    def get(self, index):
        storage = self._storage if self.initialized else None
        if (isinstance(index, torch.Tensor) and index.dim() == 1 and index.dtype in (torch.int64, torch.int32)
                and type(storage) is TensorDict and storage.batch_dims == 1 and index.device == storage.device
                and index.numel()):
            low, high = torch.aminmax(index)
            if int(low) >= 0 and int(high) < len(self):
                out = _gather(storage, index)
                if out is not None:
                    return out
        return super().get(index)


def sample_batches(buffer, n: int) -> list:
    """``n`` replay batches of ``buffer.batch_size`` from one ``buffer.sample(n * batch_size)``, cut
    into ``n`` views: for a ``RandomSampler`` the same batches as ``n`` calls of ``buffer.sample()``
    in a row (its ``torch.randint`` draw of ``n * batch_size`` indices gives those of ``n`` draws of
    ``batch_size`` and leaves the generator in the same state, ``tests/test_storage.py``), with
    TorchRL's sampling code and each leaf's gather paid once instead of ``n`` times. Any other
    sampler (without replacement, prioritized, a subclass: its state may change between draws) is
    sampled ``n`` times.

    They are the batches of sampling before each of ``n`` updates only if those updates draw
    nothing from the sampler's generator: a DDQN update draws nothing; a SAC update draws its
    actions from torch's global generator, so its buffer needs a generator of its own (TorchRL's
    ``generator=``, as the learners build their buffers). Otherwise they are still uniform replay,
    but another run's batches.
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise ValueError(f"sample_batches: n must be a non-negative integer, got {n!r}")
    if n == 0:
        return []
    if n == 1 or type(buffer.sampler) is not RandomSampler:
        return [buffer.sample() for _ in range(n)]
    size = buffer.batch_size
    if size is None:
        raise ValueError("sample_batches: the buffer has no batch_size")
    with warnings.catch_warnings():
        # TorchRL warns (once per buffer) that a batch size given to sample() overrides the
        # buffer's: here that is the point
        warnings.filterwarnings("ignore", message="Got conflicting batch_sizes", category=UserWarning)
        batch = buffer.sample(n * size)
    return list(batch.split(size))


def has_own_generator(buffer) -> bool:
    """Whether a TorchRL ``ReplayBuffer`` samples from a generator of its own (built with
    ``generator=`` or given one by ``set_rng``) rather than torch's global one. TorchRL keeps it in
    the buffer's ``_rng`` attribute and offers no getter; its ``state_dict`` saves it there too."""
    return getattr(buffer, "_rng", None) is not None
