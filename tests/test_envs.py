"""Simple MiniGrid (thesis Section 5.1.1), the generic env contract, rendering (Figure 5.2) and the
gymnasium goal-env adapter."""
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium import spaces
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from lrgp_torchrl.envs import SimpleMiniGridEnv, make_env
from lrgp_torchrl.envs.gym_adapter import GymGoalEnv, make_gym_goal_env
from lrgp_torchrl.envs.minigrid import FORWARD, TURN_LEFT, TURN_RIGHT
from lrgp_torchrl.envs.render import AGENT, GOAL, WALL, render_minigrid, save_gif, show, stack_colors

GRIDS = ["minigrid_empty", "minigrid_fourrooms"]


def rollout_states(env, steps, action_seed):
    """Observations and goals of ``steps`` random steps with partial resets."""
    g = torch.Generator().manual_seed(action_seed)
    td = env.reset()
    out = [torch.cat([td["observation"], td["desired_goal"]], -1)]
    for _ in range(steps):
        td["action"] = torch.randint(3, env.batch_size, generator=g)
        _, td = env.step_and_maybe_reset(td)
        out.append(torch.cat([td["observation"], td["desired_goal"]], -1))
    return torch.stack(out)


def set_agent(env, x, y, d):
    env._state = torch.tensor([float(x), float(y), float(d)]).expand(*env.batch_size, 3).clone()


def step(env, action):
    td = TensorDict(action=torch.as_tensor(action).expand(env.batch_size).clone(), batch_size=env.batch_size)
    return env.step(td)["next"]


# --- contract -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", GRIDS)
@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_check_env_specs(name, batch_size):
    env = make_env(name, batch_size=batch_size, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert td[key].dtype == torch.float32
    assert env.goal_spec.shape == (2,)
    assert torch.equal(td["achieved_goal"], td["observation"][..., :2])


# --- layouts --------------------------------------------------------------------------------------
def test_fourrooms_layout_n15():
    env = make_env("minigrid_fourrooms", seed=0)
    assert env.free_cells.shape[0] == 200
    doors = {(7, 3), (7, 11), (3, 7), (11, 7)}
    for x in range(15):
        for y in range(15):
            expect_wall = (x == 7 or y == 7) and (x, y) not in doors
            assert bool(env.walls[x, y]) == expect_wall, (x, y)
    for x, y in doors:
        assert not env.walls[x, y]


def test_empty_layout_n15():
    env = make_env("minigrid_empty", seed=0)
    assert env.free_cells.shape[0] == 225 and not env.walls.any()


@pytest.mark.parametrize("name", GRIDS)
def test_start_never_equals_goal_and_is_free(name):
    env = make_env(name, batch_size=(2048,), seed=3)
    for _ in range(5):
        td = env.reset()
        start, goal = td["achieved_goal"], td["desired_goal"]
        assert not (start == goal).all(-1).any()
        assert not env.walls[start[:, 0].long(), start[:, 1].long()].any()
        assert not env.walls[goal[:, 0].long(), goal[:, 1].long()].any()
    assert set(td["observation"][:, 2].unique().tolist()) == {0.0, 1.0, 2.0, 3.0}


# --- dynamics -------------------------------------------------------------------------------------
@pytest.mark.parametrize("x,y,d", [(0, 0, 2), (0, 0, 3), (14, 14, 0), (14, 14, 1)])
def test_forward_into_border_stays(x, y, d):
    env = make_env("minigrid_empty", seed=0)
    env.reset()
    env._goal = torch.tensor([7.0, 7.0])
    set_agent(env, x, y, d)
    nxt = step(env, FORWARD)
    assert nxt["observation"].tolist() == [x, y, d]


def test_forward_into_wall_stays_and_through_door_moves():
    env = make_env("minigrid_fourrooms", seed=0)
    env.reset()
    env._goal = torch.tensor([0.0, 0.0])
    set_agent(env, 6, 2, 0)  # facing the wall column x=7 at y=2
    assert step(env, FORWARD)["observation"].tolist() == [6, 2, 0]
    set_agent(env, 6, 3, 0)  # facing the door (7, 3)
    assert step(env, FORWARD)["observation"].tolist() == [7, 3, 0]
    set_agent(env, 3, 6, 1)  # facing the door (3, 7), moving down
    assert step(env, FORWARD)["observation"].tolist() == [3, 7, 1]


@pytest.mark.parametrize("name", ["minigrid_empty", "minigrid_fourrooms"])
def test_tabulated_dynamics_equal_the_direct_ones(name, monkeypatch):
    """A step reads the next state from a table built by ``_transition``; an env too large for
    the table computes it directly: both give the same episodes."""
    import lrgp_torchrl.envs.minigrid as mg

    tabulated = make_env(name, batch_size=64, seed=3)
    monkeypatch.setattr(mg, "_MAX_TABLE_KEYS", 0)
    direct = make_env(name, batch_size=64, seed=3)
    assert tabulated._next_state is not None and direct._next_state is None
    gen = torch.Generator().manual_seed(0)
    a, b = tabulated.reset(), direct.reset()
    moves = 0
    for _ in range(300):
        action = torch.randint(0, 3, (64,), generator=gen)
        before = a["observation"]
        out, a = tabulated.step_and_maybe_reset(a.set("action", action))
        out_b, b = direct.step_and_maybe_reset(b.set("action", action))
        assert (out == out_b).all() and (a == b).all()
        moves += int((out["next", "observation"][:, :2] != before[:, :2]).any(-1).sum())
    assert moves > 1000  # the agents walked, through the table


def test_turns_change_only_direction():
    env = make_env("minigrid_empty", seed=0)
    env.reset()
    env._goal = torch.tensor([0.0, 0.0])
    set_agent(env, 5, 5, 0)
    seen = []
    for _ in range(4):
        seen.append(step(env, TURN_RIGHT)["observation"].tolist())
    assert seen == [[5, 5, 1], [5, 5, 2], [5, 5, 3], [5, 5, 0]]
    assert step(env, TURN_LEFT)["observation"].tolist() == [5, 5, 3]
    assert step(env, FORWARD)["observation"].tolist() == [5, 4, 3]  # dir 3 = -y (up)


def test_reward_and_terminated_on_reaching_goal():
    env = make_env("minigrid_empty", batch_size=(2,), seed=0)
    env.reset()
    env._goal = torch.tensor([[3.0, 4.0], [3.0, 4.0]])
    env._state = torch.tensor([[2.0, 4.0, 0.0], [2.0, 4.0, 2.0]])  # env 0 faces the goal, env 1 faces away
    nxt = step(env, FORWARD)
    assert nxt["reward"].tolist() == [[0.0], [-1.0]]
    assert nxt["terminated"].tolist() == [[True], [False]]
    assert nxt["done"].tolist() == [[True], [False]]
    assert not nxt["truncated"].any()
    assert env.goal_achieved(nxt["achieved_goal"], nxt["desired_goal"]).tolist() == [True, False]


def test_goal_reached_with_any_orientation_and_goal_achieved_vectorised():
    env = make_env("minigrid_empty", seed=0)
    a = torch.tensor([[1.0, 2.0], [1.0, 3.0], [4.0, 2.0]])
    assert env.goal_achieved(a, torch.tensor([1.0, 2.0])).tolist() == [True, False, False]


@pytest.mark.parametrize("size", [5, 15])
def test_truncation_at_8n(size):
    env = make_env("minigrid_empty", batch_size=(3,), size=size, seed=0)
    env.reset()
    assert env.max_episode_steps == 8 * size
    for t in range(1, 8 * size + 1):
        nxt = step(env, TURN_LEFT)  # turning never reaches the goal (start != goal)
        assert bool(nxt["truncated"].all()) == (t == 8 * size), t
        assert not nxt["terminated"].any()
    assert nxt["done"].all() and (nxt["reward"] == -1).all()


def test_same_seed_same_episodes_different_seeds_differ():
    a = rollout_states(make_env("minigrid_fourrooms", batch_size=(8,), seed=11), 200, action_seed=0)
    b = rollout_states(make_env("minigrid_fourrooms", batch_size=(8,), seed=11), 200, action_seed=0)
    c = rollout_states(make_env("minigrid_fourrooms", batch_size=(8,), seed=12), 200, action_seed=0)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    env = make_env("minigrid_empty", batch_size=(8,), seed=5)  # set_seed replays the episodes too
    first = env.reset()["observation"].clone()
    env.set_seed(5)
    assert torch.equal(env.reset()["observation"], first)


@pytest.mark.parametrize("name", GRIDS + ["pendulum"])
def test_partial_reset_touches_only_masked_envs(name):
    env = make_env(name, batch_size=(6,), seed=0)
    td = env.reset()
    for _ in range(3):  # move away from the start
        td["action"] = env.action_spec.rand()
        td = env.step(td)["next"]
    state_before = td.select("observation", "desired_goal").clone()
    steps_before = env._steps.clone()
    mask = torch.tensor([True, False, True, False, False, False])
    internal_before = (env._state if hasattr(env, "_state") else env.state).clone()
    td["_reset"] = mask.unsqueeze(-1)  # as step_and_maybe_reset does: the other envs keep their entries
    td_reset = env.reset(td)
    internal = env._state if hasattr(env, "_state") else env.state
    assert torch.equal(internal[~mask], internal_before[~mask]) and not torch.equal(internal[mask], internal_before[mask])
    assert torch.equal(td_reset["observation"][~mask], state_before["observation"][~mask])
    assert torch.equal(td_reset["desired_goal"][~mask], state_before["desired_goal"][~mask])
    assert torch.equal(env._steps[~mask], steps_before[~mask]) and (env._steps[mask] == 0).all()
    assert not torch.equal(td_reset["observation"][mask], state_before["observation"][mask])


# --- bad input ------------------------------------------------------------------------------------
def test_bad_actions_raise():
    env = make_env("minigrid_empty", batch_size=(4,), seed=0)
    env.reset()
    with pytest.raises(ValueError, match="actions must be 0"):
        step(env, 3)
    with pytest.raises(ValueError, match="actions must be 0"):
        step(env, -1)
    with pytest.raises(ValueError, match=r"action has shape \(4, 2\)"):
        env.step(TensorDict(action=torch.zeros(4, 2, dtype=torch.long), batch_size=[4]))
    with pytest.raises(TypeError, match="integers 0..2.*float"):
        step(env, 1.0)


def test_bad_env_options_raise():
    with pytest.raises(ValueError, match="unknown env 'nope'"):
        make_env("nope")
    with pytest.raises(ValueError, match="size must be an integer >= 2, got 1"):
        make_env("minigrid_empty", size=1)
    with pytest.raises(ValueError, match="size must be an integer >= 2, got 2.5"):
        make_env("minigrid_empty", size=2.5)
    with pytest.raises(ValueError, match="FourRooms needs size >= 5, got 3"):
        make_env("minigrid_fourrooms", size=3)
    with pytest.raises(TypeError, match="'colour'"):
        make_env("minigrid_empty", colour="red")
    with pytest.raises(ValueError, match="unknown layout 'maze'"):
        SimpleMiniGridEnv(layout="maze")


# --- rendering (Figure 5.2) -----------------------------------------------------------------------
def colour_present(frame, colour):
    return bool((frame == np.asarray(colour, dtype=np.uint8)).all(-1).any())


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_render_minigrid(batch_size):
    env = make_env("minigrid_fourrooms", size=9, batch_size=batch_size, seed=0)
    env.reset()
    stack = torch.tensor([[0.0, 0.0], [2.0, 6.0], [8.0, 8.0]])
    frame = env.render(goal_stack=stack, cell=12)
    assert frame.shape == (11 * 12, 11 * 12, 3) and frame.dtype == np.uint8
    for colour in (*stack_colors(3), AGENT, GOAL, WALL):
        assert colour_present(frame, colour), colour
    assert (frame[:12] == WALL).all() and (frame[:, -12:] == WALL).all()  # the outer border
    # the gradient runs dark (bottom) to light (top, reached first)
    lum = stack_colors(3).astype(float).sum(-1)
    assert lum[0] < lum[1] < lum[2]
    # the agent triangle sits in its cell and points in its direction
    set_agent(env, 4, 2, 0)
    f = render_minigrid(env, cell=16, index=0 if batch_size else None)
    cell_px = f[(2 + 1) * 16:(2 + 2) * 16, (4 + 1) * 16:(4 + 2) * 16]
    red = (cell_px == np.asarray(AGENT, dtype=np.uint8)).all(-1)
    cols = red.sum(0)
    assert red.any() and cols[4] > cols[11] > 0  # pointing +x: wide at the back, narrow at the tip


def test_render_minigrid_goal_stack_per_env_and_errors(tmp_path):
    env = make_env("minigrid_empty", size=5, batch_size=(2,), seed=0)
    env.reset()
    stacks = torch.full((2, 3, 2), float("nan"))  # [B, depth, 2] padded with NaN
    stacks[1, 0] = torch.tensor([1.0, 1.0])
    f0, f1 = env.render(index=0, goal_stack=stacks), env.render(index=1, goal_stack=stacks)
    c = stack_colors(1)[0]
    assert not colour_present(f0, c) and colour_present(f1, c)
    with pytest.raises(IndexError, match="out of range"):
        env.render(index=2)
    with pytest.raises(ValueError, match="goals of dimension 2"):
        env.render(goal_stack=torch.zeros(3, 3))
    save_gif([f0, f1], tmp_path / "a.gif", fps=5)
    from PIL import Image

    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 2
    with pytest.raises(ValueError, match="at least one frame"):
        save_gif([], tmp_path / "b.gif")
    import matplotlib

    matplotlib.use("Agg")
    ax = show(env, index=1)
    assert ax.images[0].get_array().shape == f1.shape


# --- gymnasium goal-env adapter -------------------------------------------------------------------
class TinyGoalEnv(gymnasium.Env):
    """A point in [-1, 1]^2 moved by 0.25 * action; the goal is a random point."""

    def __init__(self, scalar_api=False, continuing_task=False):
        box = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self.observation_space = spaces.Dict(observation=box, achieved_goal=box, desired_goal=box)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.continuing_task = continuing_task
        if not scalar_api:
            self.distance_threshold = 0.1
        self.scalar_api = scalar_api

    def _obs(self):
        return dict(observation=self.pos.copy(), achieved_goal=self.pos.copy(), desired_goal=self.goal.copy())

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.goal = self.np_random.uniform(-1, 1, 2), self.np_random.uniform(-1, 1, 2)
        return self._obs(), {}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.25 * np.asarray(action, dtype=np.float64), -1, 1)
        o = self._obs()
        return o, float(self.compute_reward(o["achieved_goal"], o["desired_goal"], {})), False, False, {}

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -(np.linalg.norm(achieved_goal - desired_goal, axis=-1) > 0.1).astype(np.float64)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        if self.scalar_api:  # like PointMaze: one goal at a time
            return bool(np.linalg.norm(achieved_goal - desired_goal) <= 0.2)
        return np.zeros(np.shape(achieved_goal)[:-1], dtype=bool)  # like Fetch: never


gymnasium.register("TinyGoal-v0", entry_point=TinyGoalEnv, max_episode_steps=20)


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_gym_adapter_specs_and_sparse_reward(batch_size):
    env = make_gym_goal_env("TinyGoal-v0", batch_size=batch_size, seed=0)
    check_env_specs(env, seed=0)
    assert env.tolerance == 0.1 and env.max_episode_steps == 20 and tuple(env.batch_size) == batch_size
    env.reset()
    inner = [env.env] if not batch_size else env.env.envs
    for i, e in enumerate(inner):  # env 0 sits on its goal, the others far from it
        e.unwrapped.goal = np.array([0.5, 0.5])
        e.unwrapped.pos = np.array([0.5, 0.5]) if i == 0 else np.array([-0.5, -0.5])
    nxt = env.step(TensorDict(action=torch.zeros(*batch_size, 2), batch_size=batch_size))["next"]
    reward, term = nxt["reward"].reshape(-1), nxt["terminated"].reshape(-1)
    assert reward[0] == 0 and term[0] and (reward[1:] == -1).all() and not term[1:].any()
    assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])


class InPlaceObsGoalEnv(TinyGoalEnv):
    """TinyGoal with float32 observations handed out in the same arrays every step, written in place."""

    def __init__(self):
        super().__init__()
        box = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(observation=box, achieved_goal=box, desired_goal=box)
        self._out = {k: np.zeros(2, dtype=np.float32) for k in ("observation", "achieved_goal", "desired_goal")}

    def _obs(self):
        for k, v in (("observation", self.pos), ("achieved_goal", self.pos), ("desired_goal", self.goal)):
            self._out[k][:] = v
        return self._out


def test_gym_adapter_copies_observations_a_gym_env_reuses():
    """A step's tensors keep their values after later steps (the collector and HER hold them until
    the episode ends), even where the gymnasium env writes its observation arrays in place."""
    env = GymGoalEnv(InPlaceObsGoalEnv(), max_episode_steps=20)
    env.set_seed(0)
    td = env.reset()
    td["action"] = torch.full((2,), 0.5)
    first = env.step(td)["next"]["observation"]
    kept = first.clone()
    second = env.step(td)["next"]["observation"]
    assert not torch.equal(second, kept)  # the point moved
    assert torch.equal(first, kept)


def test_gym_adapter_goal_achieved_sources():
    env = make_gym_goal_env("TinyGoal-v0", seed=0)  # distance_threshold 0.1 beats the never-true compute_terminated
    a = torch.tensor([[0.0, 0.0], [0.0, 0.09], [0.0, 0.15]])
    assert env.goal_achieved(a, torch.zeros(2)).tolist() == [True, True, False]
    env = make_gym_goal_env("TinyGoal-v0", tolerance=0.12, seed=0)
    assert env.goal_achieved(a, torch.zeros(2)).tolist() == [True, True, False]
    env = make_gym_goal_env("TinyGoal-v0", scalar_api=True, goal_tolerance=0.1, seed=0)  # compute_terminated
    assert env.goal_achieved(a, torch.zeros(2)).tolist() == [True, True, True]
    assert env.goal_achieved(a.reshape(3, 1, 2).expand(3, 2, 2), torch.tensor([0.0, 0.5])).shape == (3, 2)
    with pytest.raises(ValueError, match="pass goal_tolerance"):
        make_gym_goal_env("TinyGoal-v0", scalar_api=True)
    with pytest.raises(ValueError, match="continuing task"):
        make_gym_goal_env("TinyGoal-v0", scalar_api=True, continuing_task=True, goal_tolerance=0.1)


def test_gym_adapter_truncation_partial_reset_and_seed():
    env = make_gym_goal_env("TinyGoal-v0", batch_size=(4,), seed=1, max_episode_steps=5)
    td = env.reset()
    start = td["desired_goal"].clone()
    for t in range(1, 6):
        td["action"] = torch.zeros(4, 2)
        nxt = env.step(td)["next"]
        assert bool(nxt["truncated"][~nxt["terminated"]].all()) == (t == 5)
        td = nxt
    mask = torch.tensor([True, False, False, True])
    td["_reset"] = mask.unsqueeze(-1)
    td = env.reset(td)
    assert torch.equal(td["desired_goal"][~mask], start[~mask])
    assert not torch.equal(td["desired_goal"][mask], start[mask])
    assert env._steps.tolist() == [0, 5, 5, 0]
    again = make_gym_goal_env("TinyGoal-v0", batch_size=(4,), seed=1).reset()
    other = make_gym_goal_env("TinyGoal-v0", batch_size=(4,), seed=2).reset()
    assert torch.equal(again["desired_goal"], start) and not torch.equal(other["desired_goal"], start)


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_gym_adapter_finished_envs_absorb_until_reset(batch_size):
    """Stepping a batch with finished envs in it (batched evaluation does) is not gymnasium's
    AssertionError: a finished env repeats its last transition until it is reset."""
    env = make_gym_goal_env("TinyGoal-v0", batch_size=batch_size, seed=0, max_episode_steps=4)
    inner = [env.env] if not batch_size else env.env.envs
    td = env.reset()
    zero = TensorDict(action=torch.zeros(*batch_size, 2), batch_size=batch_size)
    for t in range(4):
        if t == 1:  # env 0 reaches its goal at step 2; the others run to gymnasium's time limit (4)
            inner[0].unwrapped.goal = inner[0].unwrapped.pos.copy()
        nxt = env.step(zero.clone())["next"]
    done = nxt["done"].reshape(-1)
    assert done.all() and nxt["terminated"].reshape(-1)[0] and nxt["truncated"].reshape(-1)[1:].all()
    first = nxt.clone()
    again = env.step(zero.clone())["next"]  # every env finished: a no-op
    assert (again == first).all()
    if batch_size:
        # reset env 1 only; env 0 (terminated) and env 2 (truncated by gymnasium) stay finished
        mask = torch.tensor([False, True, False])
        td = env.reset(TensorDict(_reset=mask.unsqueeze(-1), batch_size=batch_size))
        assert env._steps.tolist() == [2, 0, 4]  # env 0's episode ended at step 2
        move = TensorDict(action=torch.full((3, 2), 0.5), batch_size=batch_size)
        nxt = env.step(move)["next"]
        for k in ("observation", "desired_goal", "terminated", "truncated", "reward"):
            assert torch.equal(nxt[k][~mask], first[k][~mask]), k
        assert not nxt["done"][1] and not torch.equal(nxt["observation"][1], td["observation"][1])
        assert env._steps.tolist() == [2, 1, 4]
        td = env.reset(TensorDict(_reset=~mask.unsqueeze(-1), batch_size=batch_size))  # fresh episodes
        assert env._steps.tolist() == [0, 1, 0]
        nxt = env.step(move)["next"]
        assert not nxt["done"].any() and env._steps.tolist() == [1, 2, 1]
    else:
        td = env.reset()
        assert not env.step(zero.clone())["next"]["done"].any()


def test_gym_adapter_bad_input():
    env = make_gym_goal_env("TinyGoal-v0", batch_size=(2,), seed=0)
    env.reset()
    with pytest.raises(ValueError, match="out of the action space"):
        env.step(TensorDict(action=torch.full((2, 2), 1.5), batch_size=[2]))
    with pytest.raises(ValueError, match=r"action has shape \(2, 3\)"):
        env.step(TensorDict(action=torch.zeros(2, 3), batch_size=[2]))
    with pytest.raises(ValueError, match="unknown gymnasium env id 'Nope-v0'"):
        make_gym_goal_env("Nope-v0")
    with pytest.raises(ValueError, match="Dict observation space"):
        make_gym_goal_env("CartPole-v1")
    with pytest.raises(ValueError, match="autoreset_mode"):
        GymGoalEnv(gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("TinyGoal-v0")] * 2))


@pytest.mark.parametrize("name", ["minigrid_empty", "minigrid_fourrooms", "pendulum", "gym:TinyGoal-v0"])
@pytest.mark.parametrize("batch", [(), (4,)])
def test_step_next_equals_step(name, batch):
    def build():
        if name.startswith("gym:"):
            return make_gym_goal_env(name[4:], batch_size=batch, seed=3)
        return make_env(name, batch_size=batch, seed=3)

    envs = [build() for _ in range(2)]
    tds = [env.reset() for env in envs]
    torch.manual_seed(0)
    for _ in range(30):
        action = envs[0].action_spec.rand()
        via_step = envs[0].step(tds[0].set("action", action.clone()))["next"]
        direct = envs[1].step_next(tds[1].set("action", action.clone()))
        assert set(via_step.keys(True, True)) == set(direct.keys(True, True))
        for key in via_step.keys(True, True):
            assert torch.equal(via_step[key], direct[key]), key
        done = via_step["done"].reshape(batch)
        if bool(done.any()):
            mask = done.reshape(*batch, 1)
            tds = [env.reset(TensorDict(_reset=mask, batch_size=batch)) for env in envs]
        else:
            tds = [via_step.clone(), direct.clone()]
    with pytest.raises(KeyError, match="action"):
        envs[1].step_next(tds[1].exclude("action"))


def test_make_env_takes_an_int_batch_size_and_the_package_exports_every_env():
    import lrgp_torchrl.envs as envs

    assert make_env("minigrid_empty", batch_size=3, size=5).batch_size == torch.Size([3])
    assert envs.make_gym_goal_env is make_gym_goal_env and envs.GymGoalEnv is GymGoalEnv
    assert isinstance(make_env("pendulum", batch_size=2), envs.GoalPendulumEnv)
    with pytest.raises(AttributeError):
        envs.no_such_env


# --- PointMaze (gymnasium-robotics, the .[robotics] extra) -----------------------------------------
def test_pointmaze_without_the_extra_says_how_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "gymnasium_robotics", None)  # import fails as if not installed
    with pytest.raises(ImportError, match=r"\.\[robotics\]"):
        make_env("pointmaze", batch_size=2)


def test_pointmaze_through_the_adapter():
    pytest.importorskip("gymnasium_robotics")
    env = make_env("pointmaze", batch_size=3, seed=0)
    check_env_specs(env)
    # the goal space is the maze's free area (the desired_goal box is unbounded), with PointMaze's
    # own 0.45 threshold as tolerance
    assert env.goal_space.low.tolist() == [-1.5, -1.5] and env.goal_space.high.tolist() == [1.5, 1.5]
    assert env.goal_space.tolerance.tolist() == pytest.approx([0.45, 0.45])
    td = env.reset()
    assert (td["desired_goal"].abs() <= 1.5).all()
    g = td["achieved_goal"]
    assert env.goal_achieved(g, g + 0.3).all() and not env.goal_achieved(g, g + 0.5).any()
    assert make_env("pointmaze", maze="Medium", batch_size=1).goal_space.high.tolist() == [3.0, 3.0]
    with pytest.raises(ValueError, match="maze"):
        make_env("pointmaze", maze="NoSuchMaze")


@pytest.mark.parametrize("kwargs", [{}, {"scalar_api": True, "goal_tolerance": 0.2}])
def test_gym_adapter_success_agrees_with_the_wrapped_envs_own_signal(kwargs):
    """On rollouts that reach their goals, the adapter's ``terminated`` (its ``goal_achieved``) is the
    wrapped env's own success signal, step by step: ``compute_reward(...) == 0`` for a Fetch-like
    env (``distance_threshold``), ``compute_terminated(...)`` for a PointMaze-like one."""
    env = make_gym_goal_env("TinyGoal-v0", batch_size=(8,), seed=3, **kwargs)
    inner = env.env.envs[0].unwrapped
    td = env.reset()
    alive = torch.ones(8, dtype=torch.bool)
    g = torch.Generator().manual_seed(0)
    successes = 0
    for _ in range(20):
        toward = (td["desired_goal"] - td["achieved_goal"]).clamp(-1, 1)
        td["action"] = (toward + 0.3 * torch.randn(8, 2, generator=g)).clamp(-1, 1).float()
        nxt = env.step(td)["next"]
        for i in alive.nonzero().flatten().tolist():
            ag, dg = nxt["achieved_goal"][i].double().numpy(), nxt["desired_goal"][i].double().numpy()
            own = (bool(inner.compute_terminated(ag, dg, {})) if kwargs
                   else bool(inner.compute_reward(ag, dg, {}) == 0))
            assert bool(nxt["terminated"][i]) == own, (i, ag, dg)
            successes += own
        alive &= ~nxt["done"].reshape(-1)
        td = nxt
        if not alive.any():
            break
    assert successes >= 4  # the check saw successes, not only failures
