"""LRGP's two levels' updates side by side (``train.parallel_levels``): the high level's updates in
a second thread, drawing only from generators of its own, give bitwise the result of one level
after the other; errors in either thread surface; the setting resolves where it can and is
refused, naming it, where it cannot."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from lrgp_torchrl.config import ConfigError, register_configs, validate_all
from lrgp_torchrl.training.learners import FlatLearner, LRGPLearner

REPO = Path(__file__).resolve().parents[1]
register_configs()

#: a 5x5 grid, tiny networks and buffers, four episodes side by side, eager updates
SMALL = ["env.size=5", "agent.high.buffer_size=500", "agent.low.buffer_size=500", "agent.high.batch_size=16",
         "agent.low.batch_size=16", "agent.high.hidden=[16,16]", "agent.low.hidden=[16,16]", "logger=none",
         "train.num_envs=4", "agent.low.compile=false", "agent.high.compile=false"]


@pytest.fixture(autouse=True)
def _one_thread():
    """The learners here run at one torch thread (a level's share of two); restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def learner_of(*overrides, seed: int = 0, cls=LRGPLearner):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[*SMALL, *overrides])
    validate_all(cfg)
    torch.manual_seed(seed)  # as train() does
    return cls(cfg, seed)


def drive(learner, episodes: int) -> None:
    """What the training loop does: collect, set the schedule, update."""
    done = 0
    for stats in learner.episodes():
        done += stats.shape[0]
        learner.set_episode(done)
        learner.update(stats.shape[0])
        if done >= episodes:
            return


def tensors_of(state) -> list:
    out = []
    if torch.is_tensor(state):
        return [state]
    if isinstance(state, dict):
        for key in sorted(state, key=str):
            out += tensors_of(state[key])
    elif isinstance(state, (list, tuple)):
        for v in state:
            out += tensors_of(v)
    return out


def assert_same_state(a, b) -> None:
    ta, tb = tensors_of(a), tensors_of(b)
    assert len(ta) == len(tb) and ta
    for x, y in zip(ta, tb):
        assert x.shape == y.shape and torch.equal(x, y)


@pytest.mark.parametrize("high", ["sac", "ddqn"])
def test_side_by_side_updates_are_bitwise_those_of_one_level_after_the_other(high):
    """Two threads, one torch thread each, against both levels in turn at one torch thread: the
    same networks, optimiser states, buffers and generators after 60 episodes of training; and
    the side-by-side learner did use its second thread."""
    side = learner_of(f"agent.high={high}", "threads=2", "train.parallel_levels=true")
    drive(side, 60)  # (each learner's training right after it is seeded: the global generator is shared)
    turn = learner_of(f"agent.high={high}", "threads=1", "train.parallel_levels=false")
    drive(turn, 60)
    assert side.parallel_levels and not turn.parallel_levels
    assert side._worker is not None  # the high level's updates ran in the second thread
    assert side.updates == turn.updates > 0
    assert side.high.update_count == turn.high.update_count > 10
    for key in ("low", "high", "low_buffer", "high_buffer"):
        assert_same_state(side.state_dict()[key], turn.state_dict()[key])
    side.close()
    turn.close()


@pytest.mark.parametrize("high", ["sac", "ddqn"])
def test_the_high_levels_updates_leave_the_global_generator_alone(high):
    """Its replay batches and its update noise come from its own generators (saved in the
    buffer's and the agent's state); the low level's updates still use torch's global one."""
    learner = learner_of(f"agent.high={high}")
    drive(learner, 12)  # both buffers hold batches
    assert len(learner.high_buffer) >= learner.high_buffer.batch_size
    global_before = torch.get_rng_state()
    buffer_before = learner.high_buffer._rng.get_state()
    losses, done = learner._update(learner.high, learner.high_buffer, 3)
    assert done == 3 and losses is not None
    assert torch.equal(torch.get_rng_state(), global_before)
    assert not torch.equal(learner.high_buffer._rng.get_state(), buffer_before)
    if high == "sac":
        state = learner.high.state_dict()["_extra_state"]["generator"]
        assert torch.equal(state, learner.high.generator.get_state())
    learner._update(learner.low, learner.low_buffer, 1)
    assert not torch.equal(torch.get_rng_state(), global_before)


def test_an_agents_generator_is_part_of_its_state_and_only_set_where_it_is_used():
    learner = learner_of()
    agent = learner.high  # SAC on the fused path
    state = agent.state_dict()
    torch.randn(3, generator=agent.generator)
    assert not torch.equal(agent.generator.get_state(), state["_extra_state"]["generator"])
    agent.load_state_dict(state)
    assert torch.equal(agent.generator.get_state(), state["_extra_state"]["generator"])
    with pytest.raises(TypeError, match="torch.Generator"):
        agent.set_generator(1234)
    for overrides in (["agent.high=td3"], ["agent.high.update_path=lean"]):
        other = learner_of(*overrides)
        assert not other.high.draws_from_generator and other.high.generator is None
        with pytest.raises(ValueError, match="global"):
            other.high.set_generator(torch.Generator())


def test_an_error_in_either_thread_surfaces_after_both_threads_stopped(monkeypatch):
    learner = learner_of("threads=2")
    drive(learner, 12)  # past the first updates, which run in turn
    assert learner._both_built
    finished = threading.Event()

    def slow_high(batch):
        time.sleep(0.2)
        finished.set()
        raise RuntimeError("high failed")

    def failing_low(batch):
        raise RuntimeError("low failed")

    monkeypatch.setattr(learner.low, "update", failing_low)
    monkeypatch.setattr(learner.high, "update", slow_high)
    with pytest.raises(RuntimeError, match="low failed"):
        learner.update(1)
    assert finished.is_set()  # it waited for the high level's thread before raising
    monkeypatch.undo()
    monkeypatch.setattr(learner.high, "update", lambda batch: (_ for _ in ()).throw(RuntimeError("high failed")))
    with pytest.raises(RuntimeError, match="high failed"):
        learner.update(1)
    learner.close()
    assert learner._worker is None


@pytest.mark.parametrize("overrides, expected", [
    (["threads=2"], True),  # the default (null): wherever it can
    (["threads=1"], False),  # one thread: nothing to share out
    (["threads=2", "agent.high=td3"], False),  # TD3's target noise comes from the global generator
    (["threads=2", "agent.high=ddpg"], True),
    (["threads=2", "train.parallel_levels=false"], False),
])
def test_parallel_levels_resolves_where_it_can(overrides, expected):
    assert learner_of(*overrides).parallel_levels is expected


def test_a_flat_baseline_has_one_level():
    assert learner_of("algo=ddqn_her", "threads=2", cls=FlatLearner).parallel_levels is False


def test_true_where_the_built_high_agent_cannot_is_a_config_error(monkeypatch):
    """A SAC setting the fused update does not handle runs the stock loss: ``true`` then fails
    naming the key (null falls back to one level after the other)."""
    from lrgp_torchrl.modules import agents

    monkeypatch.setattr(agents, "fused_update_or_reason", lambda loss, compile=None: "a test's setting")
    with pytest.raises(ConfigError, match="train.parallel_levels"):
        learner_of("threads=2", "train.parallel_levels=true")
    assert learner_of("threads=2").parallel_levels is False
