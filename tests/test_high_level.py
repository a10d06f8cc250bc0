"""LRGP high-level transitions (thesis Section 4.3.2)."""
import itertools
import math

import pytest
import torch
from tensordict import TensorDict

from lrgp_torchrl.data.high_level import (
    batched_high_level_transitions,
    count_high_level_transitions,
    high_level_transitions,
    penalty_transitions,
)


A, B, C, D = range(4)


def abcd_endpoints():
    """Runs A -> B -> C -> D; states s_r = (10 r, -r), goals sgm(s_r) = (r,) so rows decode."""
    r = torch.arange(4.0)
    return TensorDict({"observation": torch.stack([10 * r, -r], -1), "achieved_goal": r.unsqueeze(-1)}, [4])


def state(r):
    return [10.0 * r, -float(r)]


def rows(td):
    """(state, action, goal, reward) rows as Python lists."""
    return [
        (o, a[0], g[0], rw[0])
        for o, a, g, rw in zip(
            td["observation"].tolist(), td["action"].tolist(), td["desired_goal"].tolist(),
            td["next", "reward"].tolist(),
        )
    ]


def test_monte_carlo_thesis_example():
    td = high_level_transitions(abcd_endpoints(), "monte_carlo")
    expected = [  # thesis Section 4.3.2: Q(A,B,B) = -1, ..., Q(A,B,D) = Q(A,C,D) = -3
        (state(A), B, B, -1), (state(B), C, C, -1), (state(C), D, D, -1),
        (state(A), B, C, -2), (state(B), C, D, -2),
        (state(A), B, D, -3), (state(A), C, D, -3),
    ]
    assert td.batch_size == (7,)
    assert rows(td) == expected
    # the return is terminal: next state s_j, terminated and done, never truncated
    assert td["next", "observation"].tolist() == [state(j) for _, _, j, _ in expected]
    assert td["next", "desired_goal"].squeeze(-1).tolist() == [j for _, _, j, _ in expected]
    assert td["next", "terminated"].all() and td["next", "done"].all() and not td["next", "truncated"].any()
    for key in (("next", "reward"), ("next", "terminated"), ("next", "done"), ("next", "truncated")):
        assert td[key].shape == (7, 1)
    assert td["next", "reward"].dtype == torch.float32 and td["next", "terminated"].dtype == torch.bool


def test_bellman_thesis_example():
    td = high_level_transitions(abcd_endpoints(), "bellman")
    expected = [  # Q(s, a, g) = r + max Q(s', a', g): r = -(k - i), s' = s_k
        (state(A), B, B, -1), (state(B), C, C, -1), (state(C), D, D, -1),
        (state(A), B, C, -1), (state(B), C, D, -1),
        (state(A), B, D, -1), (state(A), C, D, -2),
    ]
    assert rows(td) == expected
    assert td["next", "observation"].tolist() == [state(k) for _, k, _, _ in expected]
    assert td["next", "desired_goal"].squeeze(-1).tolist() == [j for _, _, j, _ in expected]
    assert td["next", "terminated"].squeeze(-1).tolist() == [k == j for _, k, j, _ in expected]
    assert (td["next", "done"] == td["next", "terminated"]).all()


def test_without_one_run_pairs():
    td = high_level_transitions(abcd_endpoints(), one_run_pairs=False)
    assert rows(td) == [(state(A), B, C, -2), (state(B), C, D, -2), (state(A), B, D, -3), (state(A), C, D, -3)]


def test_next_run_subgoals_keep_only_the_next_runs_end():
    """Every hindsight subgoal is one run from the state it is proposed in: (A,B,C), (B,C,D), (A,B,D)
    of the thesis's example, not (A,C,D), in the expansion's order; rewards unchanged."""
    for estimator, expected_rewards in (("monte_carlo", [-2, -2, -3]), ("bellman", [-1, -1, -1])):
        td = high_level_transitions(abcd_endpoints(), estimator, one_run_pairs=False, next_run_subgoals=True)
        assert [(o, a, g) for o, a, g, _ in rows(td)] == [(state(A), B, C), (state(B), C, D), (state(A), B, D)]
        assert [r for *_, r in rows(td)] == expected_rewards
    with_pairs = high_level_transitions(abcd_endpoints(), one_run_pairs=True, next_run_subgoals=True)
    assert [(a, g) for _, a, g, _ in rows(with_pairs)][:3] == [(B, B), (C, C), (D, D)]


def brute_force(n, one_run_pairs, next_run_subgoals=False):
    triples = [(i, k, j) for i, k, j in itertools.product(range(n + 1), repeat=3)
               if i < k < j and (k == i + 1 or not next_run_subgoals)]
    return triples + ([(i, i + 1, i + 1) for i in range(n)] if one_run_pairs else [])


@pytest.mark.parametrize("next_run_subgoals", [False, True])
@pytest.mark.parametrize("one_run_pairs", [True, False])
def test_counts_and_index_sets_match_brute_force(one_run_pairs, next_run_subgoals):
    for n in range(9):
        r = torch.arange(n + 1.0)
        ep = TensorDict({"observation": r.unsqueeze(-1), "achieved_goal": r.unsqueeze(-1)}, [n + 1])
        td = high_level_transitions(ep, one_run_pairs=one_run_pairs, next_run_subgoals=next_run_subgoals)
        got = sorted(zip(*(td[k].squeeze(-1).long().tolist() for k in ("observation", "action", "desired_goal"))))
        assert got == sorted(brute_force(n, one_run_pairs, next_run_subgoals)), n
        assert count_high_level_transitions(n, one_run_pairs, next_run_subgoals) == len(got)
        if n >= 1:  # the padded batch gives the same rows as one episode (cached tables per option)
            padded = TensorDict({"observation": r.expand(2, -1).unsqueeze(-1), "achieved_goal": r.expand(2, -1).unsqueeze(-1)},
                                [2, n + 1])
            batched = batched_high_level_transitions(padded, torch.tensor([n, n - 1]), "monte_carlo", one_run_pairs,
                                                     next_run_subgoals)
            assert batched.batch_size[0] == len(got) + count_high_level_transitions(n - 1, one_run_pairs,
                                                                                    next_run_subgoals)
    # thesis Figure 5.6: fewer than 4^2 transitions for 4 runs, more than 6^2 for 6
    assert count_high_level_transitions(4) < 16 < 36 < count_high_level_transitions(6)


def test_count_rejects_bad_input():
    with pytest.raises(ValueError, match="n_runs"):
        count_high_level_transitions(-1)
    with pytest.raises(TypeError, match="n_runs"):
        count_high_level_transitions(2.5)


def _batched_equals_single(endpoints, n_runs, estimator, one_run_pairs):
    """The batched expansion of ``endpoints`` is the episode-by-episode one, concatenated."""
    batched = batched_high_level_transitions(endpoints, n_runs, estimator, one_run_pairs)
    single = torch.cat(
        [high_level_transitions(endpoints[e, : n + 1], estimator, one_run_pairs)
         for e, n in enumerate(n_runs.tolist())]
    )
    assert batched.batch_size == (sum(count_high_level_transitions(n, one_run_pairs) for n in n_runs.tolist()),)
    assert (batched == single).all()
    return batched


@pytest.mark.parametrize("estimator", ["monte_carlo", "bellman"])
@pytest.mark.parametrize("one_run_pairs", [True, False])
def test_batched_equals_concatenated_single(estimator, one_run_pairs):
    g = torch.Generator().manual_seed(0)
    n_eps, length = 6, 7
    endpoints = TensorDict(
        {"observation": torch.randn(n_eps, length, 3, generator=g),
         "achieved_goal": torch.randn(n_eps, length, 2, generator=g)},
        [n_eps, length],
    )
    n_runs = torch.tensor([0, 6, 1, 3, 2, 6])
    batched = _batched_equals_single(endpoints, n_runs, estimator, one_run_pairs)
    # padding beyond n_runs is never read
    endpoints[2, 2:] = endpoints[2, 2:].apply(lambda x: torch.full_like(x, float("nan")))
    assert (batched_high_level_transitions(endpoints, n_runs, estimator, one_run_pairs) == batched).all()
    # a batch whose longest episode is shorter than the padding
    _batched_equals_single(endpoints[[1, 3, 4, 5]], torch.tensor([3, 0, 1, 2]), estimator, one_run_pairs)


def test_index_tables_cached_per_power_of_two():
    """Batches of every longest episode 0..L-1 share a few cached index tables (sizes rounded
    up to powers of two), not one table per size."""
    from lrgp_torchrl.data import high_level

    length = 41
    endpoints = TensorDict({"observation": torch.randn(1, length, 3), "achieved_goal": torch.randn(1, length, 2)},
                           [1, length])
    before = set(high_level._TABLES)
    for n in range(length):
        out = batched_high_level_transitions(endpoints, torch.tensor([n]))
        assert out.batch_size == (count_high_level_transitions(n),)
    sizes = {k[0] for k in set(high_level._TABLES) - before if k[0] <= length}
    assert sizes <= {1, 2, 4, 8, 16, 32, length}


def test_no_runs_gives_empty_transitions():
    td = high_level_transitions(abcd_endpoints()[:1])
    assert td.batch_size == (0,)
    assert td["next", "reward"].shape == (0, 1) and td["observation"].shape == (0, 2)


def test_bad_input_raises():
    ep = abcd_endpoints()
    with pytest.raises(ValueError, match="monte_carlo.*bellman"):
        high_level_transitions(ep, "td_lambda")
    with pytest.raises(KeyError, match="achieved_goal"):
        high_level_transitions(ep.exclude("achieved_goal"))
    with pytest.raises(ValueError, match="batch size"):
        high_level_transitions(ep.unsqueeze(0))
    batch = ep.unsqueeze(0)
    with pytest.raises(ValueError, match="n_runs"):
        batched_high_level_transitions(batch, torch.tensor([4]))
    with pytest.raises(ValueError, match="n_runs"):
        batched_high_level_transitions(batch, torch.tensor([1, 2]))
    with pytest.raises(TypeError, match="integer"):
        batched_high_level_transitions(batch, torch.tensor([1.0]))


def test_penalty_transitions():
    obs = torch.tensor([[1.0, 2.0, 0.0], [3.0, 4.0, 1.0]])
    proposal = torch.tensor([[5.0, 5.0], [3.0, 4.0]])
    goal = torch.tensor([[5.0, 5.0], [7.0, 7.0]])
    td = penalty_transitions(obs, proposal, goal, penalty=-16.0)
    assert td.batch_size == (2,)
    assert (td["observation"] == obs).all() and (td["next", "observation"] == obs).all()
    assert (td["action"] == proposal).all()
    assert (td["desired_goal"] == goal).all() and (td["next", "desired_goal"] == goal).all()
    assert (td["next", "reward"] == -16.0).all() and td["next", "reward"].shape == (2, 1)
    assert td["next", "terminated"].all() and td["next", "done"].all() and not td["next", "truncated"].any()
    # same keys as the expanded transitions: both go to one replay buffer
    hl = high_level_transitions(TensorDict({"observation": obs, "achieved_goal": proposal}, [2]))
    assert set(td.keys(True, True)) == set(hl.keys(True, True))
    torch.cat([hl, td])
    with pytest.raises(ValueError, match="share P"):
        penalty_transitions(obs, proposal[:1], goal, -16.0)
    with pytest.raises(ValueError, match="proposal"):
        penalty_transitions(obs, proposal[0], goal, -16.0)
    with pytest.raises(ValueError, match="finite"):
        penalty_transitions(obs, proposal, goal, math.nan)


def test_stock_loss_targets():
    """A stock TorchRL loss (DDPGLoss, TD0, gamma 1) reads the transitions unchanged: Monte Carlo
    targets are the returns, Bellman targets bootstrap from s_k unless k == j."""
    from tensordict.nn import TensorDictSequential
    from torch import nn
    from torchrl.modules import MLP, Actor, ValueOperator
    from torchrl.objectives import DDPGLoss, ValueEstimators

    class Cat(nn.Module):
        def __init__(self, n_in):
            super().__init__()
            self.mlp = MLP(in_features=n_in, out_features=1, num_cells=[8])

        def forward(self, *x):
            return self.mlp(torch.cat(x, -1))

    torch.manual_seed(0)
    actor = Actor(Cat(3), in_keys=["observation", "desired_goal"], out_keys=["action"])
    value = ValueOperator(Cat(4), in_keys=["observation", "action", "desired_goal"])
    loss = DDPGLoss(actor, value)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=1.0)

    mc = high_level_transitions(abcd_endpoints(), "monte_carlo")
    assert torch.allclose(loss(mc.clone())["target_value"], mc["next", "reward"].squeeze(-1))

    bellman = high_level_transitions(abcd_endpoints(), "bellman")
    with torch.no_grad():
        bootstrap = TensorDictSequential(actor, value)(bellman["next"].clone())["state_action_value"]
    terminated = bellman["next", "terminated"]
    expected = bellman["next", "reward"] + torch.where(terminated, 0.0, bootstrap)
    assert torch.allclose(loss(bellman.clone())["target_value"], expected.squeeze(-1))


# --- HighLevelTransitionsTransform: the expansion on a ReplayBuffer's write side ------------------
def _rb(**kw):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from lrgp_torchrl.data import HighLevelTransitionsTransform

    return ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=4, transform=HighLevelTransitionsTransform(**kw))


@pytest.mark.parametrize("estimator", ["monte_carlo", "bellman"])
def test_transform_writes_one_episodes_transitions(estimator):
    rb = _rb(estimator=estimator)
    rb.extend(abcd_endpoints())
    assert len(rb) == 7
    assert (rb[:] == high_level_transitions(abcd_endpoints(), estimator)).all()
    rb.extend(abcd_endpoints()[:1])  # no runs: nothing to write
    rb.extend(abcd_endpoints()[:3])  # A -> B -> C: 3 more
    assert len(rb) == 10
    assert (rb[7:] == high_level_transitions(abcd_endpoints()[:3], estimator)).all()
    assert rb.sample().batch_size == (4,)


def test_transform_padded_batch_with_mask_and_a_stock_loss_trains_on_it():
    g = torch.Generator().manual_seed(0)
    endpoints = TensorDict({"observation": torch.randn(3, 6, 3, generator=g),
                            "achieved_goal": torch.randn(3, 6, 2, generator=g)}, [3, 6])
    n_runs = torch.tensor([5, 0, 2])
    endpoints["mask"] = torch.arange(6) <= n_runs.unsqueeze(-1)
    rb = _rb(one_run_pairs=False)
    rb.extend(endpoints)
    expected = batched_high_level_transitions(endpoints.exclude("mask"), n_runs, one_run_pairs=False)
    assert len(rb) == expected.batch_size[0] == count_high_level_transitions(5, False) + count_high_level_transitions(2, False)
    assert (rb[:] == expected).all()
    # a stock TorchRL loss samples from the buffer and steps
    from torchrl.data import Bounded

    from lrgp_torchrl.modules import make_agent

    obs = Bounded(-3.0, 3.0, shape=(3,))
    goal = Bounded(-3.0, 3.0, shape=(2,))
    agent = make_agent("sac", obs, goal, goal, hidden=(16,), update_path="lean")
    before = [p.detach().clone() for p in agent.loss_module.parameters()]
    losses = agent.update(rb.sample())
    assert all(torch.isfinite(v).all() for v in losses.values())
    assert any(not torch.equal(b, p) for b, p in zip(before, agent.loss_module.parameters()))


def test_transform_bad_input():
    rb = _rb()
    batch = abcd_endpoints().unsqueeze(0)
    with pytest.raises(KeyError, match="'mask'"):
        rb.extend(batch)
    batch["mask"] = torch.tensor([[True, False, True, True]])
    with pytest.raises(ValueError, match="prefix"):
        rb.extend(batch)
    batch["mask"] = torch.zeros(1, 4, dtype=torch.bool)
    with pytest.raises(ValueError, match="start state"):
        rb.extend(batch)
    batch["mask"] = torch.ones(1, 4)
    with pytest.raises(ValueError, match="bool"):
        rb.extend(batch)
    with pytest.raises(KeyError, match="achieved_goal"):
        rb.extend(abcd_endpoints().exclude("achieved_goal"))
    with pytest.raises(ValueError, match="batch size"):
        rb.extend(abcd_endpoints().unsqueeze(0).unsqueeze(0))
    with pytest.raises(ValueError, match="monte_carlo"):
        _rb(estimator="td_lambda")
    assert len(rb) == 0
    from torchrl.envs import TransformedEnv

    from lrgp_torchrl.data import HighLevelTransitionsTransform
    from lrgp_torchrl.envs import make_env

    with pytest.raises(RuntimeError, match="replay-buffer transform"):
        TransformedEnv(make_env("minigrid_empty", size=5), HighLevelTransitionsTransform()).rollout(2)


def test_transform_passes_complete_transitions_and_encodes_goals_as_actions():
    """Penalty transitions go through the same buffer unexpanded; ``goal_to_action`` encodes the
    proposed goal of every row written, expanded or complete."""
    from lrgp_torchrl.data import penalty_transitions

    def encode(goals):
        return goals * 10.0

    rb = _rb(goal_to_action=encode)
    ds, dg = abcd_endpoints()["observation"].shape[-1], abcd_endpoints()["achieved_goal"].shape[-1]
    obs, prop, top = torch.randn(2, ds), torch.randn(2, dg), torch.randn(2, dg)
    penalties = penalty_transitions(obs, prop, top, -16.0)
    rb.extend(penalties.clone())
    assert len(rb) == 2
    assert torch.equal(rb[:2]["action"], prop * 10.0)
    assert (rb[:2].exclude("action") == penalties.exclude("action")).all()
    rb.extend(abcd_endpoints())
    expanded = high_level_transitions(abcd_endpoints())
    assert len(rb) == 9 and torch.equal(rb[2:]["action"], expanded["action"] * 10.0)
    with pytest.raises(TypeError, match="callable"):
        _rb(goal_to_action=3)
