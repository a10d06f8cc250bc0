"""B parallel episodes collect what B separate one-env collectors collect.

With fixed, deterministic policies and fixed reachability, a batched collector must write the same
low- and high-level transitions and yield the same episode statistics as running each env's
episodes on its own (B = 1, the thesis's protocol): its per-env bookkeeping (goal stacks, runs,
endpoints, HER, in-place resets of finished envs) must not mix envs or depend on when the other
envs' episodes end. Learned tables and policy updates are left out on purpose: with them, parallel
episodes legitimately see different tables and policies than sequential ones.
"""
import pytest
import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer

from lrgp_torchrl.collectors import HierarchicalCollector
from lrgp_torchrl.data import HERTransform, HighLevelTransitionsTransform
from lrgp_torchrl.envs.minigrid import SimpleMiniGridEnv

SIZE = 9


class ScriptedResetEnv(SimpleMiniGridEnv):
    """FourRooms whose env ``i`` plays the (start, goal) pairs of ``episodes[i]`` in order; once they
    are used up its resets set ``exhausted[i]`` (the test then takes the env out of play)."""

    def __init__(self, episodes, max_steps=40):
        super().__init__(SIZE, "fourrooms", max_steps, batch_size=(len(episodes),), seed=0)
        self.queue = [list(e) for e in episodes]
        self.exhausted = torch.zeros(len(episodes), dtype=torch.bool)

    def _reset(self, tensordict=None, **kwargs):
        self._mask = self._reset_mask(tensordict)
        return super()._reset(tensordict, **kwargs)

    def _sample_start_goal(self):
        """The next scripted (start, goal) of each env being reset; the others keep theirs."""
        state, goal = self._state.clone(), self._goal.clone()
        for i in self._mask.nonzero().flatten().tolist():  # test scaffolding, not a hot path
            if self.queue[i]:
                start, g = self.queue[i].pop(0)
                state[i], goal[i] = torch.tensor(start).float(), torch.tensor(g).float()
            else:
                self.exhausted[i] = True
        return state, goal


class HashLow:
    """Deterministic and imperfect: heads for the goal, but turns left in some states (so runs fail,
    hit their limit and the env's time limit)."""

    dirs = torch.tensor([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=torch.float32)

    def act(self, td, explore=True):
        obs, goal = td["observation"], td["desired_goal"]
        closer = ((goal - obs[:, :2]) * self.dirs[obs[:, 2].long()]).sum(-1) > 0
        action = torch.where(closer, 2, 1)
        quirk = (obs * torch.tensor([3.0, 5.0, 1.0])).sum(-1).long() % 7 == 0
        td["action"] = torch.where(quirk, 0, action).long()
        return td


class MidpointHigh:
    """Proposes the cell halfway to the top goal, shifted by a state-dependent offset: sometimes a
    good subgoal, sometimes the state's own cell or the top goal (penalised), sometimes a wall."""

    def propose(self, td, explore=True):
        obs, top = td["observation"], td["desired_goal"]
        shift = (obs[:, 2:3] - 1.5).sign() * ((obs[:, :1] + top[:, 1:]) % 3 == 0)
        return ((obs[:, :2] + top) / 2 + shift).floor().clamp(0, SIZE - 1)

    def goal_to_action(self, goals):
        return goals


class ManhattanReach:
    """Fixed reachability: within Manhattan distance 3. Learns nothing."""

    def query(self, states, goals, epsilon=0.0, generator=None):
        return (states[:, :2] - goals).abs().sum(-1) <= 3

    def add(self, states, goals):
        pass


def _collect(episodes, run_limit):
    """Play every env's scripted episodes; return the episode statistics and buffer contents."""
    env = ScriptedResetEnv(episodes)
    B = len(episodes)
    low_buffer = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=8,
                              transform=HERTransform(env.goal_achieved, B, env.max_episode_steps, strategy="final"))
    high_buffer = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=8,
                               transform=HighLevelTransitionsTransform())
    c = HierarchicalCollector(env, MidpointHigh(), HashLow(), ManhattanReach(), low_horizon=3, high_horizon=4,
                              run_limit=run_limit, low_buffer=low_buffer, high_buffer=high_buffer, seed=0)
    stats = []
    for batch in c:
        stats.append(batch)
        c.state.alive &= ~env.exhausted  # an env past its scripted episodes stays out of play
        if bool(env.exhausted.all()):
            break
    return (torch.cat(stats), low_buffer[: len(low_buffer)], high_buffer[: len(high_buffer)],
            c.episodes, c.env_steps)


def _rows(td):
    """The rows of a tensordict as a sorted list of tuples (an order-free multiset)."""
    flat = td.flatten_keys(".")
    keys = sorted(flat.keys())
    cols = torch.cat([flat[k].reshape(td.shape[0], -1).double() for k in keys], -1)
    return sorted(map(tuple, cols.tolist()))


def _episodes(n_envs, per_env, seed):
    g = torch.Generator().manual_seed(seed)
    free = (~SimpleMiniGridEnv(SIZE, "fourrooms").walls).nonzero().tolist()
    out = []
    for _ in range(n_envs):
        eps = []
        for _ in range(per_env):
            i, j = torch.randperm(len(free), generator=g)[:2].tolist()
            eps.append(([*free[i], int(torch.randint(4, (), generator=g))], free[j]))
        out.append(eps)
    return out


@pytest.mark.parametrize("run_limit", ["actions", "forward"])
def test_parallel_episodes_collect_what_one_env_at_a_time_collects(run_limit):
    episodes = _episodes(n_envs=5, per_env=4, seed=1)
    stats, low, high, n_episodes, env_steps = _collect(episodes, run_limit)
    alone = [_collect([e], run_limit) for e in episodes]
    # the scripted episodes cover what the comparison is about
    assert n_episodes == 20 and stats["success"].any() and not stats["success"].all()
    assert stats["max_proposals"].any() and stats["time_limit"].any()
    assert (high["next", "reward"] == -5).any() and len(low) > 0  # penalties and low transitions
    assert n_episodes == sum(a[3] for a in alone) and env_steps == sum(a[4] for a in alone)
    assert _rows(stats) == _rows(torch.cat([a[0] for a in alone]))
    assert _rows(low) == _rows(torch.cat([a[1] for a in alone]))
    assert _rows(high) == _rows(torch.cat([a[2] for a in alone]))
