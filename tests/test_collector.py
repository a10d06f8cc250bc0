"""The hierarchical collector on scripted episodes: goal stack pops, proposal limits, penalties,
run limits, and what it writes into the buffers."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from lrgp_torchrl.collectors import GoalStack, HierarchicalCollector
from lrgp_torchrl.data import HighLevelTransitionsTransform
from lrgp_torchrl.envs import make_env


class OracleLow:
    """Walks straight to the desired goal on an empty grid: forward if that reduces the distance,
    else turn right."""

    def __init__(self, env):
        self.dirs = torch.tensor([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=torch.float32)

    def act(self, td, explore=True):
        obs, goal = td["observation"], td["desired_goal"]
        step = self.dirs[obs[:, 2].long()]
        closer = ((goal - obs[:, :2]) * step).sum(-1) > 0
        td["action"] = torch.where(closer, torch.full_like(closer, 2, dtype=torch.long),
                                   torch.ones_like(closer, dtype=torch.long))
        return td


class ScriptedHigh:
    """Proposes ``fn(observation, desired_goal)``; the action written to the buffer is the goal."""

    def __init__(self, fn):
        self.fn = fn
        self.calls = 0

    def propose(self, td, explore=True):
        self.calls += 1
        return self.fn(td["observation"], td["desired_goal"])

    def goal_to_action(self, goals):
        return goals


class ConstReach:
    def __init__(self, value):
        self.value = value
        self.added = 0

    def query(self, states, goals, epsilon=0.0, generator=None):
        return torch.full(states.shape[:1], self.value, dtype=torch.bool)

    def add(self, states, goals):
        self.added += states.shape[0]

    def __len__(self):
        return self.added


def rb(n=100_000):
    return ReplayBuffer(storage=LazyTensorStorage(n), batch_size=8)


def high_rb(n=100_000, **kw):
    """A high-level buffer as the collector needs it: with the transition expansion."""
    return ReplayBuffer(storage=LazyTensorStorage(n), batch_size=8, transform=HighLevelTransitionsTransform(**kw))


def collector(env, high, reach, hh=5, hl=4, **kw):
    return HierarchicalCollector(env, high, OracleLow(env), reach, None, low_horizon=hl, high_horizon=hh,
                                 low_buffer=rb(), high_buffer=high_rb(), seed=0, **kw)


def test_goal_stack_pops_every_achieved_goal_from_the_top():
    s = GoalStack(2, 4, 2)
    s.reset(torch.tensor([[0.0, 0], [1, 1]]), torch.ones(2, dtype=torch.bool))
    s.push(torch.tensor([[3.0, 3], [1, 1]]), torch.ones(2, dtype=torch.bool))
    s.push(torch.tensor([[3.0, 3], [2, 2]]), torch.ones(2, dtype=torch.bool))
    same = lambda a, b: (a == b).all(-1)  # noqa: E731
    assert s.top().tolist() == [[3, 3], [2, 2]]
    popped = s.pop_achieved(torch.tensor([[3.0, 3], [1, 1]]), same, torch.ones(2, dtype=torch.bool))
    # env 0: both (3,3) on top; env 1: top (2,2) not achieved, so (1,1) below it stays
    assert popped.tolist() == [2, 0] and s.depth.tolist() == [1, 3]
    popped = s.pop_achieved(torch.tensor([[0.0, 0], [2, 2]]), same, torch.tensor([True, False]))
    assert popped.tolist() == [1, 0] and s.depth.tolist() == [0, 3]
    with pytest.raises(RuntimeError, match="overflow"):
        s.push(torch.zeros(2, 2), torch.ones(2, dtype=torch.bool))
        s.push(torch.zeros(2, 2), torch.ones(2, dtype=torch.bool))




def test_goal_stack_top_follows_resets_pushes_pops_and_loads():
    """The stack keeps its top goal between changes (no look-up per read): after any sequence of
    resets, masked pushes, pops and a load it is the goal at depth - 1 (the bottom when empty)."""
    g = torch.Generator().manual_seed(0)
    s = GoalStack(3, 5, 2)

    def expected(stack):
        return stack.goals[torch.arange(3), (stack.depth - 1).clamp(min=0)]

    def same(a, b):
        return (a == b).all(-1)

    s.reset(torch.randint(0, 4, (3, 2), generator=g).float(), torch.ones(3, dtype=torch.bool))
    for i in range(60):
        mask = torch.rand(3, generator=g) < 0.5
        op = i % 3
        if op == 0:
            s.push(torch.randint(0, 4, (3, 2), generator=g).float(), mask & (s.depth < 5))
        elif op == 1:
            s.pop_achieved(torch.randint(0, 4, (3, 2), generator=g).float(), same, mask)
        else:
            s.reset(torch.randint(0, 4, (3, 2), generator=g).float(), mask & (torch.rand(3, generator=g) < 0.3))
        assert torch.equal(s.top(), expected(s)), i
    t = GoalStack(3, 5, 2)
    t.load_state_dict(s.state_dict())
    assert torch.equal(t.top(), s.top())
def test_unreachable_goals_end_the_episode_after_hh_proposals():
    env = make_env("minigrid_empty", batch_size=(3,), size=5, seed=0)
    # propose the cell (0,0) or (4,4): distinct from most goals; unreachable by the table
    high = ScriptedHigh(lambda obs, g: torch.where((g == 0).all(-1, keepdim=True), torch.full_like(g, 4.0),
                                                   torch.zeros_like(g)))
    c = collector(env, high, ConstReach(False), hh=5)
    stats = next(iter(c))
    assert stats["max_proposals"].all() and not stats["success"].any()
    # Hh proposals; the (Hh+1)-th "not reachable" answer ends the episode without a proposal
    assert (stats["proposals"] == 5).all()
    assert (stats["steps"] == 0).all()  # a proposal never steps the env


def test_bad_proposals_become_penalty_transitions_and_are_not_pushed():
    env = make_env("minigrid_empty", batch_size=(2,), size=5, seed=1)
    high = ScriptedHigh(lambda obs, g: g.clone())  # always the top goal itself: penalised
    c = collector(env, high, ConstReach(False), hh=4)
    stats = next(iter(c))
    assert (stats["proposals"] == 4).all()
    hb = c.high_buffer
    n = stats.shape[0]
    assert len(hb) == 4 * n  # Hh bad proposals per episode, none of them pushed, no runs
    data = hb[: len(hb)]
    assert (data["next", "reward"] == -5.0).all()  # -(Hh + 1)
    assert data["next", "terminated"].all()
    assert (data["action"] == data["desired_goal"]).all()
    # a proposal achieved by the current state is penalised too
    env2 = make_env("minigrid_empty", batch_size=(2,), size=5, seed=1)
    c2 = collector(env2, ScriptedHigh(lambda obs, g: obs[:, :2].clone()), ConstReach(False), hh=3, penalty=-7.0)
    next(iter(c2))
    d2 = c2.high_buffer[: len(c2.high_buffer)]
    assert len(d2) > 0 and (d2["next", "reward"] == -7.0).all()
    assert (d2["action"] == d2["observation"][:, :2]).all()


def test_reachable_goals_are_solved_by_low_runs_and_expanded():
    env = make_env("minigrid_empty", batch_size=(4,), size=5, seed=2)
    high = ScriptedHigh(lambda obs, g: g.clone())
    c = collector(env, high, ConstReach(True), hh=5, hl=4, run_limit="actions")
    stats = next(iter(c))
    assert stats["success"].all() and (stats["proposals"] == 0).all()
    assert high.calls == 0
    # runs of at most Hl actions: at least ceil(steps / Hl) runs
    assert (stats["runs"] >= (stats["steps"] + 3) // 4).all()
    assert len(c.low_buffer) > 0 and len(c.reachability) > 0
    low = c.low_buffer[: len(c.low_buffer)]
    achieved = (low["next", "achieved_goal"] == low["desired_goal"]).all(-1, keepdim=True)
    assert (low["next", "terminated"] == achieved).all()
    assert (low["next", "reward"] == achieved.float() - 1).all()


def test_a_scripted_episode_pushes_pops_penalises_and_expands_as_written():
    """One episode on an empty 5x5 grid from (0, 0) facing +x to the goal (4, 0), a reachability
    function "within 2 cells", and the high level's proposals scripted: the goal itself (penalised:
    equal to the top goal), the agent's own cell (penalised: already achieved), then (2, 0) (pushed).
    The low level then reaches (2, 0) (popped), and (4, 0) from there (popped: success). Checked:
    the stack depth each proposal and each action saw, the goals pursued, the penalty rows, the run
    endpoints and the high-level rows they expand to (Section 4.3.2, Monte Carlo, one-run pairs)."""
    env = make_env("minigrid_empty", batch_size=(1,), size=5, seed=0)
    env._sample_start_goal = lambda: (torch.tensor([[0.0, 0.0, 0.0]]), torch.tensor([[4.0, 0.0]]))
    script = [torch.tensor([[4.0, 0.0]]), torch.tensor([[0.0, 0.0]]), torch.tensor([[2.0, 0.0]])]
    seen_depth, pursued, acted_depth = [], [], []

    class Within2(ConstReach):
        def query(self, states, goals, epsilon=0.0, generator=None):
            return (states[:, :2] - goals).abs().sum(-1) <= 2

    class Script(ScriptedHigh):
        def propose(self, td, explore=True):
            seen_depth.append(int(c.stack.depth[0]))
            return script[len(seen_depth) - 1].clone()

    class Recording(OracleLow):
        def act(self, td, explore=True):
            pursued.append(td["desired_goal"][0].tolist())
            acted_depth.append(int(c.stack.depth[0]))
            return super().act(td, explore)

    c = HierarchicalCollector(env, Script(None), Recording(env), Within2(False), None, low_horizon=4, high_horizon=5,
                              low_buffer=rb(), high_buffer=high_rb(), seed=0)
    stats = next(iter(c))
    assert stats["success"].tolist() == [True]
    assert stats["proposals"].tolist() == [3] and stats["runs"].tolist() == [2]
    assert stats["run_successes"].tolist() == [2] and stats["steps"].tolist() == [4]
    assert seen_depth == [1, 1, 1]  # the two penalised proposals were not pushed
    # (2, 0) pursued at depth 2 for two forward moves, then the episode goal at depth 1 (after the pop)
    assert pursued == [[2.0, 0.0]] * 2 + [[4.0, 0.0]] * 2 and acted_depth == [2, 2, 1, 1]
    high = c.high_buffer[: len(c.high_buffer)]
    assert len(high) == 2 + 3  # 2 penalties, then C(3, 3) + 2 rows of the 2-run episode
    penalties, expanded = high[:2], high[2:]
    assert penalties["action"].tolist() == [[4.0, 0.0], [0.0, 0.0]]
    assert (penalties["desired_goal"] == torch.tensor([4.0, 0.0])).all()
    assert (penalties["next", "reward"] == -6.0).all() and penalties["next", "terminated"].all()
    # endpoints (0,0) -> (2,0) -> (4,0): (s0, a=(2,0), g=(2,0), -1), (s1, a=(4,0), g=(4,0), -1), (s0, a=(2,0), g=(4,0), -2)
    assert expanded["observation"][:, :2].tolist() == [[0.0, 0.0], [2.0, 0.0], [0.0, 0.0]]
    assert expanded["action"].tolist() == [[2.0, 0.0], [4.0, 0.0], [2.0, 0.0]]
    assert expanded["desired_goal"].tolist() == [[2.0, 0.0], [4.0, 0.0], [4.0, 0.0]]
    assert expanded["next", "reward"].reshape(-1).tolist() == [-1.0, -1.0, -2.0]
    # the low transitions carry the subgoal pursued, rewarded for it
    low = c.low_buffer[: len(c.low_buffer)]
    assert low["desired_goal"].tolist() == pursued
    assert low["next", "reward"].reshape(-1).tolist() == [-1.0, 0.0, -1.0, 0.0]


def test_forward_run_limit_counts_forward_moves_only():
    env = make_env("minigrid_empty", batch_size=(1,), size=5, seed=3)

    class Spin(OracleLow):
        def act(self, td, explore=True):
            td["action"] = torch.ones(td.shape[0], dtype=torch.long)  # turn right forever
            return td

    # runs of only turns: "actions" ends a run after Hl actions, "forward" after 2 Hl
    for rule, length in (("actions", 3), ("forward", 6)):
        c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: g), Spin(env), ConstReach(True), None,
                                  low_horizon=3, high_horizon=2, run_limit=rule, seed=0, reset_finished=False)
        c._init_state()
        for _ in range(length - 1):
            c._tick()
            assert c.state.in_run.all()
        c._tick()
        assert not c.state.in_run.any() and c.state.runs.item() == 1


def test_evaluation_mode_writes_nothing_and_fails_stuck_runs():
    env = make_env("minigrid_empty", batch_size=(3,), size=5, seed=4)

    class Spin(OracleLow):
        def act(self, td, explore=True):
            td["action"] = torch.zeros(td.shape[0], dtype=torch.long)
            return td

    reach = ConstReach(True)
    c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: g), Spin(env), reach, None, low_horizon=2,
                              high_horizon=3, train=False, low_buffer=rb(), high_buffer=high_rb(), seed=0)
    stats = c.rollout_episodes()
    assert stats.shape[0] == 3 and stats["stuck"].all() and not stats["success"].any()
    assert len(c.low_buffer) == 0 and len(c.high_buffer) == 0 and reach.added == 0


def test_a_run_that_does_not_leave_its_cell_is_not_an_endpoint():
    """Runs that only turn end on the run limit without moving the agent's cell: they count as
    runs, but not as run endpoints for the high-level expansion (unlike the author's code, which
    keeps any change of the full state); a run that moves is one."""
    env = make_env("minigrid_empty", batch_size=(1,), size=5, seed=4)

    class Scripted:
        """Left, right (a run that turns in place), then forward, forward (a run that moves)."""

        def __init__(self):
            self.actions = iter([0, 1, 2, 2])

        def act(self, td, explore=True):
            td["action"] = torch.full((td.shape[0],), next(self.actions), dtype=torch.long)
            return td

    c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: g), Scripted(), ConstReach(True), None,
                              low_horizon=2, high_horizon=3, train=True, low_buffer=rb(), high_buffer=high_rb(), seed=0)
    c._init_state()
    _place(c, env, [0, 0, 0], [4, 4])  # facing +x, the goal in the far corner
    c._tick(), c._tick()
    assert c.state.runs.item() == 1 and c.state.n_endpoints.item() == 0  # turned in place: no endpoint
    c._tick(), c._tick()
    assert c.state.runs.item() == 2 and c.state.n_endpoints.item() == 1
    assert c.state.end_ag[0, 1].tolist() == [2.0, 0.0] == c._td["achieved_goal"][0].tolist()


def test_collector_rejects_bad_arguments():
    env = make_env("minigrid_empty", size=5)
    with pytest.raises(ValueError, match="batch_size"):
        HierarchicalCollector(env, None, None, None, low_horizon=4, high_horizon=5)
    env = make_env("minigrid_empty", batch_size=(2,), size=5)
    with pytest.raises(ValueError, match="horizons"):
        HierarchicalCollector(env, None, None, None, low_horizon=0, high_horizon=5)
    with pytest.raises(ValueError, match="run_limit"):
        HierarchicalCollector(env, None, None, None, low_horizon=4, high_horizon=5, run_limit="steps")
    with pytest.raises(ValueError, match="HighLevelTransitionsTransform"):
        HierarchicalCollector(env, None, None, None, low_horizon=4, high_horizon=5, high_buffer=rb())
    with pytest.raises(ValueError, match="test_retry"):
        HierarchicalCollector(env, None, None, None, low_horizon=4, high_horizon=5, test_retry="always")


@pytest.mark.parametrize("test_retry", ["not_allowed", "penalised"])
def test_evaluation_retries_penalised_proposals_with_noise(test_retry):
    """A deterministic high policy that proposes the top goal itself (penalised, never pushed)
    repeats it until Hh runs out unless the retry adds noise: with ``test_retry="penalised"`` the
    next proposal is moved by integer noise in {-1, 0, 1} per dimension and gets pushed."""
    env = make_env("minigrid_empty", batch_size=(16,), size=5, seed=6)
    tops = []

    def same_as_top(obs, g):
        tops.append(g.clone())
        return g.clone()

    c = HierarchicalCollector(env, ScriptedHigh(same_as_top), OracleLow(env), ConstReach(False), None,
                              low_horizon=4, high_horizon=6, train=False, seed=0, test_retry=test_retry)
    stats = c.rollout_episodes()
    assert stats["max_proposals"].all() and (stats["proposals"] == 6).all()
    tops = torch.stack(tops)  # [calls, B, 2]: the top goal each proposal was asked for
    moved = (tops != tops[0]).any(-1)  # tops[0]: the episode goals
    if test_retry == "not_allowed":
        assert not moved.any()  # the same proposal every time: nothing is ever pushed
    else:
        assert moved[-1].float().mean() > 0.5  # noisy retries got pushed and became the top
        step = (tops[1:] - tops[:-1]).abs()
        assert step.max() <= 1  # each new top is the previous one moved by the noise


def test_policy_retry_noise_draws_the_retry_from_the_exploration_policy():
    """``retry_noise="policy"``: after a penalised proposal the next one comes from the high
    agent's exploration policy (``explore=True``), not from noise around the greedy one; the greedy
    proposal is kept where no retry is due."""
    env = make_env("pendulum", batch_size=(8,), seed=0)
    calls = []
    far = torch.tensor([1.0, 3.0])

    class GreedyOnGoal(ScriptedHigh):
        def propose(self, td, explore=True):
            calls.append(explore)
            g = td["desired_goal"]
            # greedy: the top goal itself (penalised); exploring: a goal far from it (pushed)
            return far.expand_as(g).clone() if explore else g.clone()

    class Still:
        def act(self, td, explore=True):
            td["action"] = torch.zeros(td.shape[0], 1)
            return td

    c = HierarchicalCollector(env, GreedyOnGoal(None), Still(), ConstReach(False), None, low_horizon=4,
                              high_horizon=4, train=False, seed=0, test_retry="penalised", retry_noise="policy")
    c.rollout_episodes()
    assert calls[0] is False and True in calls  # greedy first, then a sampled retry
    assert (c.stack.depth >= 1).all()  # the sampled proposals were pushed
    assert torch.allclose(c.stack.goals[:, 1], far.expand(8, 2))
    with pytest.raises(ValueError, match="retry_noise"):
        HierarchicalCollector(env, None, None, None, low_horizon=4, high_horizon=5, retry_noise="gaussian")


def test_direct_test_retry_hands_the_top_goal_to_the_low_level():
    """``test_retry="direct"``: a proposal that is penalised (here the top goal itself) or that the
    reachability function does not vouch for is not pushed; the low level runs towards the top
    goal, so the oracle reaches the episode goal although the reachability function never says it
    is reachable."""
    env = make_env("minigrid_empty", batch_size=(4,), size=5, seed=2)
    high = ScriptedHigh(lambda obs, g: g.clone())
    stats = {}
    for rule in ("not_allowed", "direct"):
        c = HierarchicalCollector(env, high, OracleLow(env), ConstReach(False), None, low_horizon=20, high_horizon=3,
                                  train=False, seed=0, test_retry=rule)
        stats[rule] = c.rollout_episodes()
    assert (stats["not_allowed"]["runs"] == 0).all() and not stats["not_allowed"]["success"].any()
    assert (stats["direct"]["runs"] >= 1).all() and stats["direct"]["success"].all()
    assert (stats["direct"]["proposals"] >= 1).all()
    # a proposal that is not penalised (the cell beside the agent's) but not vouched for: not pushed either
    beside = ScriptedHigh(lambda obs, g: torch.where(obs[:, :2] < 3, obs[:, :2] + 1, obs[:, :2] - 1))
    c = HierarchicalCollector(env, beside, OracleLow(env), ConstReach(False), None, low_horizon=20, high_horizon=3,
                              train=False, seed=0, test_retry="direct")
    out = c.rollout_episodes()
    assert out["success"].all() and (c.stack.depth <= 1).all()


def test_never_visited_proposals_are_penalised():
    from lrgp_torchrl.data import VisitedGoals

    env = make_env("minigrid_fourrooms", batch_size=(2,), size=7, seed=5)
    visited = VisitedGoals(env.goal_space)
    wall = torch.tensor([[3.0, 0.0]])  # x = 7 // 2 is a wall column: never visited
    assert env.walls[3, 0]
    high = ScriptedHigh(lambda obs, g: wall.expand(obs.shape[0], 2).clone())
    c = HierarchicalCollector(env, high, OracleLow(env), ConstReach(False), visited, low_horizon=4,
                              high_horizon=3, low_buffer=rb(), high_buffer=high_rb(), seed=0)
    stats = next(iter(c))
    assert (stats["proposals"] == 3).all()
    d = c.high_buffer[: len(c.high_buffer)]
    assert len(d) == 3 * stats.shape[0] and (d["next", "reward"] == -4.0).all()
    assert (d["action"] == wall).all()
    # with epsilon 1 the history answers "allowed" regardless: the first proposal is pushed, and
    # only the repeats (equal to the top goal, now the wall) are penalised
    env2 = make_env("minigrid_fourrooms", batch_size=(2,), size=7, seed=5)
    c2 = HierarchicalCollector(env2, high, OracleLow(env2), ConstReach(False), VisitedGoals(env2.goal_space),
                               low_horizon=4, high_horizon=3, low_buffer=rb(), high_buffer=high_rb(), seed=0)
    c2.epsilon = 1.0
    next(iter(c2))
    d2 = c2.high_buffer[: len(c2.high_buffer)]
    assert len(d2) == 2 * 2 and (d2["desired_goal"] == wall).all()


def test_direct_env_steps_collect_what_public_steps_collect():
    """Goal envs are stepped through ``step_next`` (``_step`` directly); anything else through
    ``EnvBase.step``: both give the same episodes and buffers."""
    outs = []
    for public in (False, True):
        env = make_env("minigrid_fourrooms", batch_size=(3,), size=9, seed=4)
        high = ScriptedHigh(lambda obs, g: torch.where(obs[:, :1] < 4, g, obs[:, :2]))
        c = collector(env, high, ConstReach(True), hh=4, hl=3, episodes_per_batch=6)
        if public:
            c._env_step = lambda td, env=env: env.step(td)["next"]
        else:
            assert c._env_step == env.step_next
        it = iter(c)
        stats = torch.cat([next(it)["success"] for _ in range(3)])
        outs.append((stats, c.low_buffer[: len(c.low_buffer)], c.high_buffer[: len(c.high_buffer)]))
    (s0, l0, h0), (s1, l1, h1) = outs
    assert torch.equal(s0, s1) and len(l0) == len(l1) > 0 and len(h0) == len(h1)
    assert (l0 == l1).all() and (h0 == h1).all()


def test_resetting_finished_envs_keeps_the_other_envs_observations():
    """An in-place reset of the envs whose episode ended leaves the others where they are: the
    collector's next decisions see every env's true state (a partial ``EnvBase.reset`` fills the
    entries it is not given with zeros)."""
    env = make_env("minigrid_fourrooms", batch_size=(4,), size=9, seed=3)
    c = collector(env, ScriptedHigh(lambda obs, g: g.clone()), ConstReach(True), hh=3, hl=4)
    it = iter(c)
    for _ in range(12):  # a batch ends when some env's episode did; the others keep going
        next(it)
        assert torch.equal(c._td["observation"], env._state)
        assert torch.equal(c._td["achieved_goal"], env._state[:, :2])
        assert torch.equal(c._td["desired_goal"], env._goal)


def _place(c, env, start, goal):
    """Put env 0 of a one-env MiniGrid collector at ``start`` (x, y, dir) with episode ``goal``."""
    env._state = torch.tensor([start], dtype=torch.float32)
    env._goal = torch.tensor([goal], dtype=torch.float32)
    env._steps.zero_()
    c._td = TensorDict(observation=env._state.clone(), achieved_goal=env._state[:, :2].clone(),
                       desired_goal=env._goal.clone(), batch_size=[1])
    c._start_episodes(torch.ones(1, dtype=torch.bool))


class ReachOnly(ConstReach):
    """Reachable: only the goal ``g`` (so the episode goal gets a subgoal first)."""

    def __init__(self, g):
        super().__init__(False)
        self.g = torch.tensor(g)

    def query(self, states, goals, epsilon=0.0, generator=None):
        return (goals == self.g).all(-1)


def test_env_termination_ends_the_episode_a_success_only_on_its_goal():
    """Walking over the episode goal on the way to a subgoal ends the episode (the env terminates):
    a success, with the subgoal still on the stack. A termination elsewhere is a failure."""
    env = make_env("minigrid_empty", batch_size=(1,), size=5, seed=0)
    c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: torch.tensor([[3.0, 0.0]])), OracleLow(env),
                              ReachOnly([3.0, 0.0]), None, low_horizon=4, high_horizon=5, run_limit="actions",
                              train=False, reset_finished=False, seed=0)
    c._init_state()
    _place(c, env, [0, 0, 0], [1, 0])  # the subgoal (3, 0) lies beyond the goal (1, 0)
    stats = c._tick()
    assert stats["success"].tolist() == [True] and c.stack.depth.tolist() == [2]

    class TerminatesAnywhere(type(env)):
        def _step(self, td):
            out = super()._step(td)
            out["terminated"] = torch.ones_like(out["terminated"])
            out["done"] = out["terminated"].clone()
            return out

    env = TerminatesAnywhere(size=5, batch_size=(1,), seed=0)
    c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: torch.tensor([[3.0, 0.0]])), OracleLow(env),
                              ReachOnly([3.0, 0.0]), None, low_horizon=4, high_horizon=5, run_limit="actions",
                              train=False, reset_finished=False, seed=0)
    c._init_state()
    _place(c, env, [0, 0, 0], [4, 4])
    stats = c._tick()
    assert stats.shape[0] == 1 and stats["success"].tolist() == [False]


def test_a_run_that_reaches_its_subgoal_is_never_stuck():
    """Continuous goals: a run can end within tolerance of both its start and its subgoal; it
    reached the subgoal, so the evaluation must not fail it as "stuck"."""
    import math

    env = make_env("pendulum", batch_size=(1,), seed=0, start_noise=0.0)

    class NotTheEpisodeGoal(ConstReach):
        def query(self, states, goals, epsilon=0.0, generator=None):
            return ~(goals.abs() < 1e-6).all(-1)

    class Push:
        def act(self, td, explore=True):
            td["action"] = torch.full((td.shape[0], 1), -2.0)
            return td

    sub = torch.tensor([[math.pi - 0.2, 0.0]])  # 0.2 rad from the start: not achieved there
    c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: sub.clone()), Push(), NotTheEpisodeGoal(False), None,
                              low_horizon=15, high_horizon=15, train=False, seed=0)
    stats = c.rollout_episodes()
    assert stats["run_successes"][0] >= 1
    assert not stats["stuck"].any()


def test_on_a_continuous_state_space_only_an_exact_return_is_stuck():
    """A test-time run that ends within tolerance of its start but not in its exact start state
    has moved the state (a deterministic policy would not repeat it): the episode goes on; one that
    returns to the exact start state (zero torque, upright at rest: sin(0) = 0) fails it as stuck."""
    import math

    class Torque:
        def __init__(self, u):
            self.u = u

        def act(self, td, explore=True):
            td["action"] = torch.full((td.shape[0], 1), self.u)
            return td

    bottom = torch.tensor([[math.pi - 1e-3, 0.0]])  # the episode goal here: far from the start
    for u, expect_stuck in ((0.0, True), (0.05, False)):
        env = make_env("pendulum", batch_size=(1,), seed=0, start_noise=0.0)
        c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: g), Torque(u), ConstReach(True), None,
                                  low_horizon=3, high_horizon=15, train=False, reset_finished=False, seed=0)
        c._init_state()
        env._goal = bottom.clone()  # the episode goal (the env's own is the top, where it starts here)
        td = env.set_state(0.0, 0.0)
        c._td = TensorDict(observation=td["observation"], achieved_goal=td["achieved_goal"],
                           desired_goal=bottom.clone(), batch_size=[1])
        c._start_episodes(torch.ones(1, dtype=torch.bool))
        out = [c._tick() for _ in range(3)]
        assert out[:2] == [None, None] and c.state.runs.item() == 1  # one run of Hl = 3 actions ended
        # torque 0.05 for 3 steps moves the angle by ~1e-4 rad, far less than the tolerance
        assert env.goal_achieved(c.state.run_ag[:, 0], c.state.run_ag[:, 3]).item()
        if expect_stuck:
            assert out[2] is not None and out[2]["stuck"].tolist() == [True]
        else:
            assert out[2] is None and c.state.alive.item(), "a run that moved the state must not end the episode"


def test_reachability_negatives_come_only_from_runs_that_used_their_horizon():
    """Section 4.3.3: a learned classifier's negative is a run of Hl steps that missed its goal,
    not a run the env's time limit cut short."""

    class Recording(ConstReach):
        learns_from_negatives = True

        def __init__(self):
            super().__init__(True)
            self.negatives = []

        def add_negative(self, states, goals):
            self.negatives.append((states.clone(), goals.clone()))

    for max_steps, hl, expected in ((2, 4, 0), (50, 2, 1)):
        env = make_env("minigrid_empty", batch_size=(1,), size=5, seed=0, max_steps=max_steps)
        reach = Recording()
        c = HierarchicalCollector(env, ScriptedHigh(lambda o, g: g), OracleLow(env), reach, None, low_horizon=hl,
                                  high_horizon=5, run_limit="actions", low_buffer=rb(), high_buffer=high_rb(), seed=0,
                                  reset_finished=False)
        c._init_state()
        _place(c, env, [0, 0, 0], [3, 0])  # 3 forward moves away
        for _ in range(hl):
            c._tick()
        assert len(reach.negatives) == expected, (max_steps, hl)
        if expected:
            (states, goals), = reach.negatives
            assert states.tolist() == [[0.0, 0.0, 0.0]] and goals.tolist() == [[3.0, 0.0]]


def test_a_non_finite_proposal_raises():
    env = make_env("minigrid_empty", batch_size=(2,), size=5, seed=0)
    c = collector(env, ScriptedHigh(lambda o, g: torch.full_like(g, float("nan"))), ConstReach(False))
    with pytest.raises(RuntimeError, match="non-finite goal"):
        next(iter(c))


def test_resume_on_a_wrapped_gymnasium_env_starts_fresh_episodes():
    """A gymnasium env's state cannot be saved: a collector restored on one must restart its
    episodes, not continue HER's pending steps on envs that were reset meanwhile (which overran
    max_episode_steps on PointMaze before: HER raised on the first resumed episode)."""
    gymnasium = pytest.importorskip("gymnasium")
    import numpy as np
    from gymnasium import spaces

    from lrgp_torchrl.data import HERTransform
    from lrgp_torchrl.envs.gym_adapter import make_gym_goal_env

    class Drift(gymnasium.Env):
        """A point in [-1, 1]^2 moved by 0.1 * action towards a random goal."""
        def __init__(self):
            box = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
            self.observation_space = spaces.Dict(observation=box, achieved_goal=box, desired_goal=box)
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
            self.distance_threshold = 0.05

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.pos, self.goal = self.np_random.uniform(-1, 1, 2), self.np_random.uniform(-1, 1, 2)
            return dict(observation=self.pos.copy(), achieved_goal=self.pos.copy(), desired_goal=self.goal.copy()), {}

        def step(self, action):
            self.pos = np.clip(self.pos + 0.1 * np.asarray(action, dtype=np.float64), -1, 1)
            obs = dict(observation=self.pos.copy(), achieved_goal=self.pos.copy(), desired_goal=self.goal.copy())
            return obs, -1.0, False, False, {}

    if "DriftGoal-v0" not in gymnasium.registry:
        gymnasium.register("DriftGoal-v0", entry_point=Drift, max_episode_steps=6)

    class Still:
        def act(self, td, explore=True):
            td["action"] = torch.zeros(td.batch_size[0], 2)
            return td

    def make(seed):
        env = make_gym_goal_env("DriftGoal-v0", batch_size=(2,), seed=seed)
        assert env.restores_episodes is False
        low_buffer = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=8,
                                  transform=HERTransform(env.goal_achieved, 2, env.max_episode_steps))
        return HierarchicalCollector(env, ScriptedHigh(lambda o, g: g), Still(), ConstReach(True), None,
                                     low_horizon=3, high_horizon=2, low_buffer=low_buffer, high_buffer=high_rb(),
                                     seed=0)

    c = make(0)
    c._init_state()
    for _ in range(4):  # 4 of an episode's 6 steps
        c._tick()
    assert int(c.her.lengths.sum()) == 8  # 4 steps of 2 envs are pending
    state, low_state = c.state_dict(), c.low_buffer.state_dict()
    c2 = make(0)
    c2.low_buffer.load_state_dict(low_state)  # the buffer first: its HERTransform holds HER's pending steps
    assert int(c2.her.lengths.sum()) == 8
    c2.load_state_dict(state)
    assert int(c2.her.lengths.sum()) == 0  # dropped: the env restarts its episodes
    assert c2.episodes == c.episodes and c2.env_steps == c.env_steps
    episodes = [next(iter(c2)) for _ in range(3)]  # before the fix: HER's episode overran 6 steps
    assert sum(e.shape[0] for e in episodes) >= 3


def test_low_level_her_comes_from_the_low_buffer():
    """A low buffer that carries a HERTransform makes the collector relabel the low level's finished
    episodes (originals + hindsight copies, all written); without one, steps are written as they are;
    a transform built for another number of envs is refused."""
    from lrgp_torchrl.data import HERTransform

    env = make_env("minigrid_empty", batch_size=(2,), size=5, seed=0)
    reach_goal = ScriptedHigh(lambda obs, g: g)
    plain = collector(env, reach_goal, ConstReach(True))
    assert plain.her is None
    stats = next(iter(plain))
    n_steps = int(stats["steps"].sum())
    assert len(plain.low_buffer) == plain.env_steps and "relabelled" not in plain.low_buffer[:].keys()

    env = make_env("minigrid_empty", batch_size=(2,), size=5, seed=0)
    low_buffer = ReplayBuffer(storage=LazyTensorStorage(10_000), batch_size=8,
                              transform=HERTransform(env.goal_achieved, 2, env.max_episode_steps))
    c = HierarchicalCollector(env, reach_goal, OracleLow(env), ConstReach(True), None, low_horizon=4,
                              high_horizon=5, low_buffer=low_buffer, high_buffer=high_rb(), seed=0)
    assert c.her is low_buffer.transform[0].her
    stats = next(iter(c))
    assert int(stats["steps"].sum()) == n_steps  # the same episodes
    data = low_buffer[:]
    # the finished episodes' steps, each once as itself and once relabelled (n_relabel 1)
    assert data["relabelled"].sum() == (~data["relabelled"]).sum() == n_steps

    with pytest.raises(ValueError, match="HERTransform is built for batch_size"):
        HierarchicalCollector(make_env("minigrid_empty", batch_size=(3,), size=5, seed=0), reach_goal,
                              OracleLow(env), ConstReach(True), None, low_horizon=4, high_horizon=5,
                              low_buffer=low_buffer, high_buffer=high_rb(), seed=0)


class CoinReach(ConstReach):
    """Reachable or not by a fair coin, per query."""

    def __init__(self, seed):
        super().__init__(None)
        self.gen = torch.Generator().manual_seed(seed)

    def query(self, states, goals, epsilon=0.0, generator=None):
        return torch.rand(states.shape[0], generator=self.gen) < 0.5


@pytest.mark.parametrize("train, test_retry", [(True, "not_allowed"), (False, "not_allowed"), (False, "direct")])
def test_envs_that_do_not_act_are_never_in_a_live_run(train, test_retry):
    """EpisodeState.record_step writes every env's row and HER's append every env's step (cheaper
    than masked writes); that is sound because an env that does not act in a tick is never in a run
    of a live episode. Random proposals and a coin for reachability exercise every path."""
    env = make_env("minigrid_fourrooms", batch_size=(6,), size=7, seed=3)
    cells = env.free_cells
    gen = torch.Generator().manual_seed(1)
    high = ScriptedHigh(lambda obs, g: cells[torch.randint(len(cells), (obs.shape[0],), generator=gen)])
    c = HierarchicalCollector(env, high, OracleLow(env), CoinReach(2), None, low_horizon=3, high_horizon=3,
                              train=train, low_buffer=rb() if train else None, high_buffer=high_rb() if train else None,
                              seed=0, test_retry=test_retry)
    idle = []  # per checked tick: how many envs did not act
    init_state = c._init_state

    def init_and_watch():  # each (re)initialisation makes a new EpisodeState: watch its record_step
        init_state()
        record = c.state.record_step

        def watched(acting, *args, **kwargs):
            s = c.state
            assert not (s.alive & s.in_run & ~acting).any()
            idle.append(int((~acting).sum()))
            return record(acting, *args, **kwargs)
        c.state.record_step = watched

    c._init_state = init_and_watch
    if train:
        c._init_state()
        for _ in range(400):
            c._tick()
        assert c.episodes > 20 and len(idle) == 400
    else:
        c.rollout_episodes()
    assert sum(idle) > 0  # ticks in which some envs did not act were among those checked


def test_env_steps_counts_every_training_action_across_episodes_and_checkpoints():
    """``env_steps`` comes from the episodes' step counters (no host read per tick): it equals
    the low transitions written (a buffer without HER gets one per action), with episodes in
    progress, after a re-initialisation (an evaluation rollout on the same collector) and after a
    checkpoint; an evaluation collector counts none."""
    def make(train=True, seed=3):
        env = make_env("minigrid_fourrooms", batch_size=(4,), size=7, seed=seed)
        cells = env.free_cells
        gen = torch.Generator().manual_seed(1)
        high = ScriptedHigh(lambda obs, g: cells[torch.randint(len(cells), (obs.shape[0],), generator=gen)])
        return HierarchicalCollector(env, high, OracleLow(env), CoinReach(2), None, low_horizon=3, high_horizon=3,
                                     train=train, low_buffer=rb() if train else None,
                                     high_buffer=high_rb() if train else None, seed=0)

    c = make()
    c._init_state()
    for _ in range(157):  # mid-episode for some envs
        c._tick()
    assert c.episodes > 5 and c.env_steps == len(c.low_buffer) > 0
    assert bool((c.state.steps * c.state.alive).sum() > 0)  # some of them in episodes still running
    state = c.state_dict()
    c2 = make()
    c2.load_state_dict(state)
    assert c2.env_steps == c.env_steps
    c._init_state()  # new episodes: the steps of the dropped ones stay counted
    assert c.env_steps == len(c.low_buffer)
    for _ in range(50):
        c._tick()
    assert c.env_steps == len(c.low_buffer)
    e = make(train=False)
    e.rollout_episodes()
    assert e.env_steps == 0
