"""GatherTensorStorage: the same reads as TorchRL's LazyTensorStorage, through a cheaper path."""
import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer

from lrgp_torchrl.data import GatherTensorStorage
from lrgp_torchrl.data import storage as storage_module


def _transitions(n: int, start: int = 0) -> TensorDict:
    i = torch.arange(start, start + n)
    return TensorDict({
        "observation": torch.stack([i, i + 1, i + 2], -1).float(), "action": i % 3,
        "relabelled": i % 2 == 0,
        "next": {"observation": torch.stack([i, -i, i * 2], -1).float(), "reward": -torch.ones(n, 1),
                 "terminated": (i % 5 == 0).unsqueeze(-1)},
    }, batch_size=[n])


def _pair(capacity: int, writes):
    buffers = [ReplayBuffer(storage=cls(capacity), sampler=RandomSampler(), batch_size=32)
               for cls in (LazyTensorStorage, GatherTensorStorage)]
    for data in writes:
        for rb in buffers:
            rb.extend(data.clone())
    return buffers


def _assert_same(a: TensorDict, b: TensorDict):
    assert a.batch_size == b.batch_size and a.device == b.device
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert a.get(key).dtype == b.get(key).dtype, key
        assert torch.equal(a.get(key), b.get(key)), key


@pytest.mark.parametrize("writes", [[40], [40, 30], [100, 70]], ids=["partly filled", "two writes", "wrapped"])
def test_samples_equal_the_stock_storage(writes):
    start, data = 0, []
    for n in writes:
        data.append(_transitions(n, start))
        start += n
    stock, gather = _pair(100, data)
    for seed in range(5):
        torch.manual_seed(seed)
        a = stock.sample()
        torch.manual_seed(seed)
        b = gather.sample()
        _assert_same(a, b)


def test_the_fast_path_is_taken_for_sampled_indices(monkeypatch):
    calls = []
    real = storage_module._gather
    monkeypatch.setattr(storage_module, "_gather", lambda td, index: calls.append(index) or real(td, index))
    _, gather = _pair(100, [_transitions(40)])
    gather.sample()
    assert calls and calls[0].shape == (32,)  # (once more for the nested "next")


def test_other_reads_are_the_stock_ones():
    stock, gather = _pair(100, [_transitions(40)])
    for index in (3, slice(2, 9), torch.tensor([-1, -40, 0]), torch.arange(40) % 2 == 0,
                  torch.tensor([[1, 2], [3, 4]]), torch.tensor([], dtype=torch.long),
                  torch.tensor([1, 5, 5], dtype=torch.int32)):
        _assert_same(stock.storage.get(index), gather.storage.get(index))
    # an index past the filled rows fails as the stock read does (not the unwritten rows' zeros)
    for rb in (stock, gather):
        with pytest.raises(IndexError):
            rb.storage.get(torch.tensor([0, 40]))


def test_non_tensor_leaves_take_the_stock_path():
    data = _transitions(10)
    data.set_non_tensor("tag", "x")
    stock, gather = _pair(20, [data])
    index = torch.tensor([1, 5, 7])
    _assert_same(stock.storage.get(index).exclude("tag"), gather.storage.get(index).exclude("tag"))
    assert gather.storage.get(index)["tag"] == stock.storage.get(index)["tag"]


def test_state_dicts_load_into_either_class():
    stock, gather = _pair(100, [_transitions(40)])
    fresh_gather, fresh_stock = (ReplayBuffer(storage=cls(100), sampler=RandomSampler(), batch_size=32)
                                 for cls in (GatherTensorStorage, LazyTensorStorage))
    fresh_gather.load_state_dict(stock.state_dict())
    fresh_stock.load_state_dict(gather.state_dict())
    torch.manual_seed(0)
    a = fresh_gather.sample()
    torch.manual_seed(0)
    b = fresh_stock.sample()
    _assert_same(a, b)
    assert len(fresh_gather) == len(fresh_stock) == 40


def test_the_training_buffers_use_it():
    from omegaconf import OmegaConf

    from lrgp_torchrl.training import builders

    rb = builders.build_buffer(OmegaConf.create({"buffer_size": 10, "batch_size": 4}), "cpu")
    assert isinstance(rb.storage, GatherTensorStorage)


@pytest.mark.parametrize("generator", [False, True], ids=["global generator", "own generator"])
@pytest.mark.parametrize("n", [1, 2, 7])
def test_sample_batches_are_the_batches_of_sampling_n_times(n, generator):
    """Drawn at once, the n batches equal n ``sample()`` calls from the same generator state."""
    def buffer():
        rb = ReplayBuffer(storage=GatherTensorStorage(500), sampler=RandomSampler(), batch_size=32,
                          generator=torch.Generator().manual_seed(3) if generator else None)
        rb.extend(_transitions(300))
        return rb

    one_by_one, at_once = buffer(), buffer()
    torch.manual_seed(0)
    expected = [one_by_one.sample() for _ in range(n)]
    torch.manual_seed(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # sample_batches keeps TorchRL's batch-size warning to itself
        got = storage_module.sample_batches(at_once, n)
    assert len(got) == n
    for a, b in zip(expected, got):
        _assert_same(a, b)
    # and the generator is left where n samples leave it
    if generator:
        assert torch.equal(one_by_one._rng.get_state(), at_once._rng.get_state())
    else:
        state = torch.get_rng_state()
        torch.manual_seed(0)
        for _ in range(n):
            one_by_one.sample()
        assert torch.equal(torch.get_rng_state(), state)


def test_sample_batches_refuses_a_bad_count():
    rb = ReplayBuffer(storage=GatherTensorStorage(100), sampler=RandomSampler(), batch_size=8)
    rb.extend(_transitions(50))
    assert storage_module.sample_batches(rb, 0) == []
    for bad in (-1, 2.0, True):
        with pytest.raises(ValueError, match="non-negative integer"):
            storage_module.sample_batches(rb, bad)


def test_sample_batches_samples_other_samplers_one_by_one():
    """Any sampler but a plain ``RandomSampler`` (its state may move between draws) is asked for
    n batches of the buffer's size, one by one."""
    calls = []

    class Recording(RandomSampler):
        def sample(self, storage, batch_size):
            calls.append(batch_size)
            return super().sample(storage, batch_size)

    rb = ReplayBuffer(storage=GatherTensorStorage(100), sampler=Recording(), batch_size=8)
    rb.extend(_transitions(50))
    got = storage_module.sample_batches(rb, 4)
    assert calls == [8, 8, 8, 8] and [b.batch_size for b in got] == [torch.Size([8])] * 4
