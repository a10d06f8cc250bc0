"""Checkpoints: atomic writes, and replay buffers saved as far as they are filled."""
import os

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer

from lrgp_torchrl.training.checkpoint import buffer_state_dict, load_buffer_state_dict, save_atomic


class _Unpicklable:
    def __reduce__(self):
        raise RuntimeError("cannot pickle this")


def test_a_failed_write_keeps_the_previous_checkpoint_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "last.pt"
    save_atomic({"episode": 1}, path)
    with pytest.raises(RuntimeError, match="cannot pickle"):
        save_atomic({"episode": 2, "bad": _Unpicklable()}, path)
    assert torch.load(path, weights_only=False) == {"episode": 1}
    assert os.listdir(tmp_path) == ["last.pt"]


def _buffer(capacity=1000):
    return ReplayBuffer(storage=LazyTensorStorage(capacity), sampler=RandomSampler(), batch_size=8)


def _data(n, start=0.0):
    return TensorDict(observation=torch.arange(n, dtype=torch.float32).unsqueeze(-1) + start,
                      next=TensorDict(done=torch.arange(n) % 3 == 0, batch_size=[n]), batch_size=[n])


def test_a_partly_filled_buffer_is_saved_as_far_as_it_is_filled_and_restored_exactly(tmp_path):
    rb = _buffer()
    rb.extend(_data(10))
    save_atomic(buffer_state_dict(rb), tmp_path / "cut.pt")
    save_atomic(rb.state_dict(), tmp_path / "full.pt")
    assert os.path.getsize(tmp_path / "cut.pt") < os.path.getsize(tmp_path / "full.pt") / 2
    restored, state = _buffer(), torch.load(tmp_path / "cut.pt", weights_only=False)
    load_buffer_state_dict(restored, state)
    assert state["_storage"]["_cut_from"] == 1000  # the state itself is left as it was
    assert len(restored) == 10
    assert (restored.storage[:10] == rb.storage[:10]).all()
    # it goes on as the original does: same writes, same samples
    for b in (rb, restored):
        b.extend(_data(5, start=100.0))
    assert (restored.storage[:15] == rb.storage[:15]).all()
    torch.manual_seed(0)
    a = rb.sample()
    torch.manual_seed(0)
    assert (restored.sample() == a).all()


def test_a_wrapped_or_empty_buffer_round_trips():
    full = _buffer(capacity=8)
    full.extend(_data(13))  # wrapped: every row holds data, nothing to cut
    state = buffer_state_dict(full)
    assert "_cut_from" not in state["_storage"]
    restored = _buffer(capacity=8)
    load_buffer_state_dict(restored, state)
    assert len(restored) == 8 and (restored.storage[:8] == full.storage[:8]).all()
    empty = _buffer()
    restored = _buffer()
    load_buffer_state_dict(restored, buffer_state_dict(empty))
    assert len(restored) == 0
