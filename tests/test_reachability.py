"""Is reachable (thesis Section 4.3.3, eq. A.1) and the visited-goal history (Section 4.3.4)."""
import math

import pytest
import torch

from lrgp_torchrl.data.lookup_tables import CellTable, ToleranceTable
from lrgp_torchrl.data.reachability import MLPReachability, Reachability, TabularReachability, run_reachable_pairs
from lrgp_torchrl.data.visited_goals import VisitedGoals
from lrgp_torchrl.envs.goal_space import CellKeys, Space, normalize_angle



def minigrid_spaces(size=15):
    return (Space(low=[0, 0, 0], high=[size - 1, size - 1, 3], discrete=True),
            Space(low=[0, 0], high=[size - 1, size - 1], discrete=True))


def pendulum_space():
    return Space(low=[-math.pi, -8.0], high=[math.pi, 8.0], discrete=False, tolerance=[0.15, 1.0], angle_dims=(0,))


def random_cells(space, n, g):
    return torch.stack([torch.randint(int(lo), int(hi) + 1, (n,), generator=g) for lo, hi in
                        zip(space.low.tolist(), space.high.tolist())], -1).float()


def brute_force_contains(space, stored, queries):
    d = space.difference(queries[:, None], stored[None])
    return (d.abs() < space.tolerance).all(-1).any(-1)


# --- data gathering (Figure 4.2) ---------------------------------------------------------------
def test_run_reachable_pairs_figure_4_2():
    states = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])  # A, B, C, D
    goals = states[..., :1] + 100  # sgm
    s, g = run_reachable_pairs(states, goals, torch.tensor([3]))
    pairs = list(zip(s[:, 0].long().tolist(), (g[:, 0] - 100).long().tolist()))
    assert pairs == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]  # (A,B) (A,C) (A,D) (B,C) (B,D) (C,D)


def test_run_reachable_pairs_variable_lengths():
    lengths = torch.tensor([3, 0, 1, 2, 4])
    n_runs, length = 5, 5
    # state value encodes (run, index); padding is NaN and must never be read
    idx = torch.arange(n_runs).unsqueeze(1) * 10 + torch.arange(length)
    states = idx.float().unsqueeze(-1)
    states[torch.arange(length) > lengths.unsqueeze(1)] = float("nan")
    s, g = run_reachable_pairs(states, -states, lengths)
    expected = [(10 * e + a, -(10 * e + b)) for e, n in enumerate(lengths.tolist())
                for a in range(n + 1) for b in range(a + 1, n + 1)]
    assert list(zip(s[:, 0].long().tolist(), g[:, 0].long().tolist())) == expected
    with pytest.raises(ValueError, match="run_lengths"):
        run_reachable_pairs(states, states, torch.tensor([5, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="run_goals"):
        run_reachable_pairs(states, states[:, :3], lengths)


# --- tabular, discrete ---------------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["dense", "sorted"])
def test_discrete_exact_lookup(backend):
    ss, gs = minigrid_spaces()
    table = TabularReachability(ss, gs, backend=backend)
    assert table._table.backend == backend
    g = torch.Generator().manual_seed(0)
    states, goals = random_cells(ss, 400, g), random_cells(gs, 400, g)
    table.add(states[:200], goals[:200])
    table.add(states[:50], goals[:50])  # duplicates are one entry
    inserted = {tuple(x) for x in torch.cat([states[:200], goals[:200]], -1).tolist()}
    assert len(table) == len(inserted)
    truth = torch.tensor([tuple(x) in inserted for x in torch.cat([states, goals], -1).tolist()])
    assert truth[:200].all() and not truth[200:].all()
    assert (table.query(states, goals) == truth).all()
    # orientation matters in the state, not a nearby cell
    s0, g0 = states[:1].clone(), goals[:1].clone()
    s0[0, 2] = (s0[0, 2] + 1) % 4
    assert table.query(s0, g0).item() == ((tuple(s0[0].tolist()) + tuple(g0[0].tolist())) in inserted)
    # points off the grid are never reachable, and cannot be added
    off = torch.tensor([[15.0, 0.0, 0.0], [0.5, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    assert not table.query(off, goals[:3]).any()
    with pytest.raises(ValueError, match="states"):
        table.add(off, goals[:3])


def test_discrete_auto_backend_is_dense_for_minigrid():
    table = TabularReachability(*minigrid_spaces())
    assert table._table.backend == "dense" and table._table.n_keys == 225 * 4 * 225


@pytest.mark.parametrize("backend", ["dense", "sorted"])
def test_discrete_fifo_eviction(backend):
    table = CellTable(100, capacity=3, backend=backend)
    table.add(torch.tensor([5, 7]))
    table.add(torch.tensor([7, 9, 5]))  # 7 and 5 already stored: only 9 is new
    assert len(table) == 3 and table.keys().tolist() == [5, 7, 9]
    table.add(torch.tensor([11, 12]))  # evicts the two oldest, 5 and 7
    assert table.keys().tolist() == [9, 11, 12]
    assert table.contains(torch.tensor([5, 7, 9, 11, 12, 13, -1, 100])).tolist() == [
        False, False, True, True, True, False, False, False]
    # round trip keeps the FIFO order
    other = CellTable(100, capacity=3, backend="sorted" if backend == "dense" else "dense")
    other.load_state_dict(table.state_dict())
    other.add(torch.tensor([1]))
    assert other.keys().tolist() == [11, 12, 1]
    with pytest.raises(ValueError, match="keys"):
        table.add(torch.tensor([100]))


@pytest.mark.parametrize("backend", ["dense", "sorted"])
def test_discrete_state_dict_round_trip(backend):
    ss, gs = minigrid_spaces(7)
    g = torch.Generator().manual_seed(1)
    states, goals = random_cells(ss, 300, g), random_cells(gs, 300, g)
    table = TabularReachability(ss, gs, backend=backend)
    table.add(states[:150], goals[:150])
    other = TabularReachability(ss, gs, backend="sorted" if backend == "dense" else "dense")
    other.load_state_dict(table.state_dict())
    assert len(other) == len(table)
    assert (other.query(states, goals) == table.query(states, goals)).all()
    with pytest.raises(ValueError, match="keys"):
        TabularReachability(*minigrid_spaces(9)).load_state_dict(table.state_dict())


# --- tabular, continuous (eq. A.1) ---------------------------------------------------------------
def test_continuous_tolerance_semantics():
    sp = pendulum_space()
    table = TabularReachability(sp, sp, capacity=100)
    table.add(torch.tensor([[0.0, 0.0], [3.1, 2.0]]), torch.tensor([[1.0, 1.0], [-3.1, -7.5]]))
    q = lambda s, g: table.query(torch.tensor([s]), torch.tensor([g])).item()  # noqa: E731
    assert q([0.1, 0.9], [1.1, 0.1])  # every dimension inside its tolerance
    assert not q([0.16, 0.0], [1.0, 1.0])  # state angle outside 0.15
    assert not q([0.0, 1.0], [1.0, 1.0])  # state velocity at the tolerance (strict)
    assert not q([0.0, 0.0], [1.0, 2.05])  # goal velocity outside 1
    assert not q([0.0, 0.0], [1.2, 1.0])  # goal angle outside
    # angle wrap-around near +-pi: 3.1 and -3.1 are 0.083 rad apart
    assert q([-3.1, 2.0], [3.1, -7.5])
    assert q([3.1 - 2 * math.pi, 2.0], [-3.1 + 2 * math.pi, -7.5])  # unnormalised inputs
    assert not q([-2.9, 2.0], [-3.1, -7.5])  # 0.38 rad apart through the wrap
    assert not q([3.1, 2.0], [0.0, -7.5])


@pytest.mark.parametrize("max_grid_dims", [4, 2, 0])
def test_continuous_matches_brute_force_with_fifo(max_grid_dims):
    """Random data in clusters, a small FIFO (evictions, stale index entries, index rebuilds):
    the grid look-up equals the brute-force eq. A.1 over the points still stored."""
    sp = pendulum_space()
    joint = Space(low=[-math.pi, -8, -math.pi, -8], high=[math.pi, 8, math.pi, 8], discrete=False,
                  tolerance=[0.15, 1.0, 0.15, 1.0], angle_dims=(0, 2))
    table = ToleranceTable(joint, capacity=1500, max_grid_dims=max_grid_dims)
    g = torch.Generator().manual_seed(2)
    centres = joint.low + torch.rand(6, 4, generator=g) * (joint.high - joint.low)
    all_points = []
    for step in range(40):
        spread = torch.randn(100, 4, generator=g) * torch.tensor([0.3, 1.5, 0.3, 1.5])
        pts = centres[torch.randint(0, 6, (100,), generator=g)] + spread
        table.add(pts)
        all_points.append(pts)
        if step % 13 == 0 or step == 39:
            stored = torch.cat(all_points)[-1500:]
            assert len(table) == len(stored)
            near = stored[torch.randint(0, len(stored), (200,), generator=g)] + torch.randn(200, 4, generator=g) * 0.2
            uniform = joint.low + torch.rand(200, 4, generator=g) * (joint.high - joint.low)
            for queries in (near, uniform):
                truth = brute_force_contains(joint, stored, queries)
                assert (table.contains(queries) == truth).all()
            assert truth.sum() < len(truth) and brute_force_contains(joint, stored, near).any()
    # the table holds exactly the newest 1500 points (angles normalised)
    newest = torch.cat(all_points)[-1500:]
    newest[:, [0, 2]] = normalize_angle(newest[:, [0, 2]])
    assert torch.allclose(table.points(), newest)
    # TabularReachability on the same data agrees
    reach = TabularReachability(sp, sp, capacity=1500)
    reach.add(stored[:, :2], stored[:, 2:])
    assert (reach.query(near[:, :2], near[:, 2:]) == brute_force_contains(joint, stored, near)).all()


def test_continuous_fifo_eviction_and_round_trip():
    sp = pendulum_space()
    table = TabularReachability(sp, sp, capacity=3)
    s = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    table.add(s[:2], s[:2])
    table.add(s[2:], s[2:])  # capacity 3: the first pair is evicted
    assert len(table) == 3
    assert table.query(s, s).tolist() == [False, True, True, True]
    other = TabularReachability(sp, sp, capacity=3)
    other.load_state_dict(table.state_dict())
    assert other.query(s, s).tolist() == [False, True, True, True]
    other.add(s[:1], s[:1])  # FIFO order survived the round trip: (1, 1) is the oldest now
    assert other.query(s, s).tolist() == [True, False, True, True]
    with pytest.raises(ValueError, match="finite"):
        table.add(torch.tensor([[math.nan, 0.0]]), s[:1])
    unbounded = TabularReachability(sp, sp)
    for _ in range(3):
        unbounded.add(torch.rand(700, 2), torch.rand(700, 2))
    assert len(unbounded) == 2100


def test_epsilon_greedy():
    ss, gs = minigrid_spaces()
    table = TabularReachability(ss, gs)
    g = torch.Generator().manual_seed(3)
    states, goals = random_cells(ss, 1000, g), random_cells(gs, 1000, g)
    table.add(states[:10], goals[:10])
    assert table.query(states, goals, epsilon=1.0).all()
    truth = table.query(states, goals)
    assert truth.sum() == 10 and (table.query(states, goals, epsilon=0.0) == truth).all()
    half = table.query(states, goals, epsilon=0.5, generator=torch.Generator().manual_seed(4))
    assert (half >= truth).all() and 400 < half.sum() < 600
    again = table.query(states, goals, epsilon=0.5, generator=torch.Generator().manual_seed(4))
    assert (half == again).all()
    with pytest.raises(ValueError, match="epsilon"):
        table.query(states, goals, epsilon=1.5)


def test_mismatched_dims_raise():
    ss, gs = minigrid_spaces()
    sp = pendulum_space()
    for table in (TabularReachability(ss, gs), TabularReachability(sp, sp), MLPReachability(sp, sp, hidden=(8,))):
        s, g = torch.zeros(4, ss.dim if table.state_space is ss else 2), torch.zeros(4, 2)
        with pytest.raises(ValueError, match="goals"):
            table.query(s, torch.zeros(4, 3))
        with pytest.raises(ValueError, match="states"):
            table.add(torch.zeros(4, 5), g)
        with pytest.raises(ValueError, match="pair up"):
            table.query(s, g[:3])
    with pytest.raises(ValueError, match="backend"):
        TabularReachability(ss, gs, backend="hash")


# --- MLP classifier ------------------------------------------------------------------------------
def test_mlp_reachability_learns_separable_problem():
    """Reachable iff the goal is within 2 of the state on a line (positives), unreachable beyond
    4 (negatives, far fewer: the class-balanced batches still learn both)."""
    torch.manual_seed(0)
    line = Space(low=[0.0], high=[10.0], discrete=False, tolerance=[0.1])
    mlp = MLPReachability(line, line, hidden=(32, 32), lr=1e-2, capacity=5000)
    s = torch.rand(3000, 1) * 10
    g = (s + (torch.rand(3000, 1) * 4 - 2)).clamp(0, 10)
    mlp.add(s, g)
    s_neg = torch.rand(300, 1) * 10
    g_neg = torch.rand(300, 1) * 10
    far = (g_neg - s_neg).abs() > 4
    mlp.add_negative(s_neg[far].unsqueeze(-1), g_neg[far].unsqueeze(-1))
    assert math.isnan(MLPReachability(line, line, hidden=(8,)).update())
    first = mlp.update(n_batches=1, batch_size=128)
    for _ in range(300):
        last = mlp.update(n_batches=1, batch_size=128)
    assert last < first / 3
    test_s = torch.rand(500, 1) * 10
    test_g = torch.rand(500, 1) * 10
    dist = (test_g - test_s).abs().squeeze(-1)
    pred = mlp.query(test_s, test_g)
    clear = (dist < 1.5) | (dist > 4.5)
    accuracy = (pred[clear] == (dist[clear] < 1.5)).float().mean()
    assert accuracy > 0.95
    assert mlp.query(test_s, test_g, epsilon=1.0).all()
    assert len(mlp) == 3000
    other = MLPReachability(line, line, hidden=(32, 32), lr=1e-2, capacity=5000)
    other.load_state_dict(mlp.state_dict())
    assert (other.query(test_s, test_g) == pred).all() and len(other) == len(mlp)


# --- visited goals (Section 4.3.4) ---------------------------------------------------------------
@pytest.mark.parametrize("backend", ["dense", "sorted"])
def test_visited_goals_discrete(backend):
    _, gs = minigrid_spaces()
    visited = VisitedGoals(gs, backend=backend)
    walls = torch.tensor([[7.0, y] for y in range(15) if y not in (3, 11)])
    free = torch.tensor([[x, y] for x in range(15) for y in range(15) if x != 7 or y in (3, 11)], dtype=torch.float32)
    visited.add(free)
    visited.add(free[:20])
    assert len(visited) == len(free) == 225 - 13
    assert visited.query(free).all() and not visited.query(walls).any()
    assert not visited.query(torch.tensor([[15.0, 0.0], [3.5, 2.0]])).any()  # off the grid
    assert visited.query(walls, epsilon=1.0).all()
    other = VisitedGoals(gs)
    other.load_state_dict(visited.state_dict())
    assert other.query(free).all() and not other.query(walls).any()
    with pytest.raises(ValueError, match="goals"):
        visited.add(torch.zeros(3, 3))
    with pytest.raises(ValueError, match="goals"):
        visited.add(torch.tensor([[20.0, 0.0]]))


@pytest.mark.parametrize("backend,capacity", [("dense", None), ("dense", 50), ("sorted", None)])
@pytest.mark.parametrize("check", [True, False])
def test_visited_goals_masked_add_adds_exactly_the_masked_rows(backend, capacity, check):
    """The collector's per-step add (``mask``: the envs that acted) equals adding ``goals[mask]``,
    also when one cell appears in a masked and an unmasked row of the same call."""
    _, gs = minigrid_spaces()
    gen = torch.Generator().manual_seed(0)
    masked, indexed = VisitedGoals(gs, capacity=capacity, backend=backend), VisitedGoals(gs, capacity=capacity, backend=backend)
    for _ in range(30):
        goals = torch.randint(0, 15, (8, 2), generator=gen).float()
        goals[1] = goals[0]  # the same cell, once kept and once masked out
        mask = torch.rand(8, generator=gen) < 0.5
        mask[0], mask[1] = False, True
        masked.add(goals, check=check, mask=mask)
        indexed.add(goals[mask], check=check)
    cells = torch.tensor([[x, y] for x in range(15) for y in range(15)], dtype=torch.float32)
    assert len(masked) == len(indexed) > 0
    assert (masked.query(cells) == indexed.query(cells)).all()
    if check:
        with pytest.raises(ValueError, match="mask"):
            masked.add(cells[:3], mask=torch.ones(2, dtype=torch.bool))


def test_visited_goals_masked_add_on_a_continuous_space():
    sp = pendulum_space()
    visited = VisitedGoals(sp)
    visited.add(torch.tensor([[3.1, 0.0], [1.0, 0.0]]), check=False, mask=torch.tensor([True, False]))
    assert visited.query(torch.tensor([[3.1, 0.0], [1.0, 0.0]])).tolist() == [True, False]


def test_visited_goals_continuous():
    sp = pendulum_space()
    visited = VisitedGoals(sp, capacity=2)
    visited.add(torch.tensor([[3.1, 0.0], [0.0, 5.0]]))
    goals = torch.tensor([[-3.1, 0.5], [0.1, 4.1], [1.0, 0.0], [0.0, 6.5]])
    assert visited.query(goals).tolist() == [True, True, False, False]
    visited.add(torch.tensor([[1.0, 0.0]]))  # FIFO of 2: (3.1, 0) is evicted
    assert visited.query(goals).tolist() == [False, True, True, False]
    other = VisitedGoals(sp, capacity=2)
    other.load_state_dict(visited.state_dict())
    assert other.query(goals).tolist() == [False, True, True, False] and len(other) == 2
    gen = torch.Generator().manual_seed(0)
    assert visited.query(goals, epsilon=1.0, generator=gen).all()


def test_both_reachability_functions_are_the_collectors_reachability_interface():
    states, goals = minigrid_spaces(5)
    for r in (TabularReachability(states, goals), MLPReachability(states, goals)):
        assert isinstance(r, Reachability)
    assert not TabularReachability(states, goals).learns_from_negatives
    assert MLPReachability(states, goals).learns_from_negatives


@pytest.mark.parametrize("low, high, exact", [([0, 0], [14, 14], True), ([-3, 2, 0], [4, 9, 3], True),
                                              ([0, 0, 0, 0], [999, 999, 99, 99], False)])
def test_cell_keys_are_the_mixed_radix_index_by_either_path(low, high, exact):
    """CellKeys takes one addmv where float32 sums are exact (boxes under 2^24 keys): the keys
    are the integer arithmetic's, every cell a distinct key in 0..n-1, and from_index inverts them."""
    space = Space(low=low, high=high, discrete=True)
    keys = space._keys
    assert keys.exact_f32 == exact
    gen = torch.Generator().manual_seed(0)
    lo, hi = torch.tensor(low, dtype=torch.float32), torch.tensor(high, dtype=torch.float32)
    x = torch.floor(lo + torch.rand(5000, len(low), generator=gen) * (hi - lo + 1)).clamp(max=hi)
    x[0], x[1] = lo, hi  # the corners: keys 0 and n - 1
    strides = torch.tensor([math.prod(space.cells[i + 1:]) for i in range(len(low))])
    expected = ((x - lo).long() * strides).sum(-1)
    got = space.index(x)
    assert got.dtype == torch.long and torch.equal(got, expected)
    assert got[0] == 0 and got[1] == space.n_cells - 1
    assert torch.equal(space.index(x.unsqueeze(0)), expected.unsqueeze(0))  # any leading dims
    assert torch.equal(space.from_index(got), x)
    assert torch.equal(CellKeys(lo, hi).to("cpu")(x), expected)
