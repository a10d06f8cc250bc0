"""Goal Pendulum (thesis Section 5.1.2, eq. 5.1-5.2, Table A.5) and its rendering (Figure 5.3)."""
import math
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import gymnasium
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from lrgp_torchrl.envs import make_env, normalize_angle
from lrgp_torchrl.envs.pendulum import GoalPendulumEnv
from lrgp_torchrl.envs.render import GOAL, ROD, render_pendulum, stack_colors


def step(env, torque):
    td = TensorDict(action=torch.as_tensor(torque, dtype=torch.float32).expand(*env.batch_size, 1).clone(),
                    batch_size=env.batch_size)
    return env.step(td)["next"]


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_check_env_specs(batch_size):
    env = make_env("pendulum", batch_size=batch_size, seed=0)
    check_env_specs(env, seed=0)
    assert env.action_spec.shape == (*batch_size, 1)
    assert env.action_spec.space.low.min() == -2 and env.action_spec.space.high.max() == 2
    assert env.goal_spec.shape == (2,) and env.max_episode_steps == 200
    td = env.reset()
    assert td["observation"].shape == (*batch_size, 3) and td["observation"].dtype == torch.float32
    assert (td["desired_goal"] == 0).all()


def test_matches_gymnasium_pendulum_v1_step_for_step():
    gym_env = gymnasium.make("Pendulum-v1")
    gym_env.reset(seed=0)
    env = GoalPendulumEnv(seed=0, dtype=torch.float64, max_steps=1000)
    rng = np.random.default_rng(0)
    for theta0, theta_dot0 in [(3.0, 0.5), (-0.3, -6.0), (math.pi - 1e-3, 7.9)]:
        gym_env.unwrapped.state = np.array([theta0, theta_dot0])
        env.set_state(theta0, theta_dot0)
        for t in range(100):
            u = rng.uniform(-2.0, 2.0, size=(1,)).astype(np.float32)
            obs_gym, *_ = gym_env.step(u)
            nxt = step(env, torch.from_numpy(u))
            th_gym, thd_gym = gym_env.unwrapped.state
            th, thd = env.state.tolist()
            assert abs(normalize_angle(torch.tensor(th - th_gym, dtype=torch.float64)).item()) < 1e-5, t
            assert abs(thd - thd_gym) < 1e-5, t
            np.testing.assert_allclose(nxt["observation"].numpy(), obs_gym, atol=1e-5)
    assert -math.pi <= env.state[0] < math.pi  # we keep theta normalised


def test_float32_dynamics_track_float64():
    e32, e64 = GoalPendulumEnv(seed=0), GoalPendulumEnv(seed=0, dtype=torch.float64)
    e32.set_state(2.0, 0.0)
    e64.set_state(2.0, 0.0)
    for u in torch.linspace(-2, 2, 30):
        step(e32, u), step(e64, u)
    assert torch.allclose(e32.state.double(), e64.state, atol=1e-3)


def test_start_near_bottom_with_zero_velocity():
    env = make_env("pendulum", batch_size=(2000,), seed=1)
    td = env.reset()
    theta, theta_dot = td["achieved_goal"].unbind(-1)
    dist_from_bottom = normalize_angle(theta - math.pi).abs()
    assert (dist_from_bottom <= 0.2 + 1e-6).all() and dist_from_bottom.max() > 0.15
    assert (theta > 0).any() and (theta < 0).any()  # both sides of the bottom
    assert (theta_dot == 0).all()
    assert torch.allclose(td["observation"][:, 0], torch.cos(theta), atol=1e-6)
    assert torch.allclose(td["observation"][:, 1], torch.sin(theta), atol=1e-6)
    assert not env.goal_achieved(td["achieved_goal"], td["desired_goal"]).any()


def test_goal_achieved_tolerances_and_angle_wrap():
    env = make_env("pendulum", seed=0)
    g = torch.zeros(2)
    cases = [((2 * math.pi - 0.1, 0.0), True), ((0.14, 0.0), True), ((0.16, 0.0), False), ((-0.16, 0.0), False),
             ((0.0, 0.99), True), ((0.0, -1.01), False), ((2 * math.pi - 0.2, 0.0), False)]
    a = torch.tensor([c for c, _ in cases])
    assert env.goal_achieved(a, g).tolist() == [ok for _, ok in cases]
    assert env.goal_achieved(torch.tensor([math.pi - 0.05, 0.0]), torch.tensor([-math.pi + 0.05, 0.0]))
    # sgm maps the observation (cos, sin, thdot) to (atan2(sin, cos), thdot): theta = 2 pi - 0.1 -> -0.1
    td = env.set_state(2 * math.pi - 0.1, 0.5)
    assert torch.allclose(td["achieved_goal"], torch.tensor([-0.1, 0.5]), atol=1e-6)


def test_sparse_reward_termination_and_truncation():
    env = make_env("pendulum", batch_size=(2,), max_steps=5, seed=0)
    env.reset()
    env.set_state(torch.tensor([0.0, math.pi]), torch.tensor([0.0, 0.0]))  # env 0 at the goal, env 1 at the bottom
    nxt = step(env, 0.0)
    assert nxt["reward"].tolist() == [[0.0], [-1.0]]
    assert nxt["terminated"].tolist() == [[True], [False]] and not nxt["truncated"].any()
    env.reset()
    for t in range(1, 6):
        nxt = step(env, 0.0)
        assert (nxt["reward"] == -1).all() and not nxt["terminated"].any()
        assert bool(nxt["truncated"].all()) == (t == 5) and torch.equal(nxt["done"], nxt["truncated"])


def test_same_seed_same_episodes():
    def starts(seed):
        env = make_env("pendulum", batch_size=(16,), seed=seed)
        return torch.stack([env.reset()["observation"] for _ in range(3)])

    assert torch.equal(starts(4), starts(4)) and not torch.equal(starts(4), starts(5))


def test_bad_input_raises():
    env = make_env("pendulum", batch_size=(4,), seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"within \[-2.0, 2.0\].*2.5"):
        step(env, 2.5)
    with pytest.raises(ValueError, match="finite"):
        step(env, float("nan"))
    with pytest.raises(ValueError, match=r"action has shape \(4,\), expected \(4, 1\)"):
        env.step(TensorDict(action=torch.zeros(4), batch_size=[4]))
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        GoalPendulumEnv(max_steps=0)
    with pytest.raises(ValueError, match="start_noise"):
        GoalPendulumEnv(start_noise=-0.1)
    with pytest.raises(ValueError, match="angle_tolerance"):
        GoalPendulumEnv(angle_tolerance=0)
    with pytest.raises(ValueError, match="dtype"):
        GoalPendulumEnv(dtype=torch.int64)
    with pytest.raises(ValueError, match=r"\|theta_dot\| must be <= 8"):
        env.set_state(0.0, 9.0)
    with pytest.raises(ValueError, match="broadcast to the batch size"):
        env.set_state(torch.zeros(3), 0.0)
    with pytest.raises(TypeError, match="'spin'"):
        make_env("pendulum", spin=1)


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_render_pendulum(batch_size):
    env = make_env("pendulum", batch_size=batch_size, seed=0)
    env.reset()
    stack = [[0.0, 0.0], [1.5, -4.0], [-2.0, 3.0]]
    frame = env.render(goal_stack=stack, size=160)
    assert frame.shape == (160, 160, 3) and frame.dtype == np.uint8
    for colour in (*stack_colors(3), ROD):
        assert (frame == np.asarray(colour, dtype=np.uint8)).all(-1).any(), colour
    # the rod points down at the start (theta ~ pi) and up at theta = 0
    rod = (frame == np.asarray(ROD, dtype=np.uint8)).all(-1)
    assert rod[110:, 60:100].any() and not rod[:60].any()
    env.set_state(0.0, 0.0)
    rod = (render_pendulum(env, size=160) == np.asarray(ROD, dtype=np.uint8)).all(-1)
    assert rod[:60, 60:100].any() and not rod[110:].any()
    # a subgoal at theta = pi / 2 (counter-clockwise from up) is drawn on the left
    f = render_pendulum(env, goal_stack=torch.tensor([[math.pi / 2, 0.0]]), size=160)
    mark = (f == stack_colors(1)[0]).all(-1)
    assert mark[:, :40].any() and not mark[:, 120:].any()
    assert (f == np.asarray(GOAL, dtype=np.uint8)).all(-1)[:40].any()  # the episode goal, up
