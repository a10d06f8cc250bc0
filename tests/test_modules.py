"""Goal-conditioned networks, agents, epsilon schedule and goal proposer (lrgp_torchrl.modules)."""
import io
import math
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot, Unbounded

from lrgp_torchrl.envs import Space, make_env
from lrgp_torchrl.modules import (EpsilonSchedule, GoalConditionedMLP, GoalProposer, action_spec_for, make_agent,
                                  make_high_agent)

SIZE = 5
SMALL = (32, 32)  # hidden widths for tests that only check plumbing


@pytest.fixture(scope="module")
def env():
    return make_env("minigrid_empty", size=SIZE, seed=0)


@pytest.fixture(scope="module")
def benv():
    return make_env("minigrid_empty", size=SIZE, batch_size=(6,), seed=1)


def obs_spec(env):
    return env.observation_spec["observation"]


def low_agent(env, **kw):
    return make_agent("ddqn", obs_spec(env), env.goal_spec, env.action_spec, name="low", **kw)


def make_batch(action, n, obs_dim=3, goal_dim=2, high=SIZE - 1.0, reward=None, done=True, seed=0):
    g = torch.Generator().manual_seed(seed)
    reward = -torch.randint(0, 4, (n, 1), generator=g).float() if reward is None else reward
    flag = torch.full((n, 1), done, dtype=torch.bool)
    return TensorDict({
        "observation": torch.randint(0, int(high) + 1, (n, obs_dim), generator=g).float(),
        "desired_goal": torch.randint(0, int(high) + 1, (n, goal_dim), generator=g).float(),
        "action": action,
        "next": {"observation": torch.randint(0, int(high) + 1, (n, obs_dim), generator=g).float(),
                 "desired_goal": torch.zeros(n, goal_dim), "reward": reward, "done": flag,
                 "terminated": flag.clone()},
    }, [n])


def fill_next_goal(batch):
    batch["next", "desired_goal"] = batch["desired_goal"].clone()
    return batch


# --- networks ----------------------------------------------------------------------------------
def test_mlp_scales_inputs_to_unit_box():
    net = GoalConditionedMLP(([0, 0, 0], [4, 4, 3]), ([0, 0], [4, 4]), 3, hidden=(8,))
    low = torch.tensor([[0.0, 0, 0, 0, 0]])
    high = torch.tensor([[4.0, 4, 3, 4, 4]])
    assert torch.allclose(torch.addcmul(net.offset, low, net.scale), -torch.ones(1, 5))
    assert torch.allclose(torch.addcmul(net.offset, high, net.scale), torch.ones(1, 5))
    # an infinite bound leaves the dimension unscaled; an action input adds its own bounds
    net = GoalConditionedMLP(([-math.inf], [math.inf]), ([0], [2]), 1, action_bounds=([-2], [2]), hidden=(8,))
    assert net.scale.tolist() == [1.0, 1.0, 0.5] and net.offset.tolist() == [0.0, -1.0, 0.0]
    out = net(torch.zeros(4, 7, 1), torch.zeros(4, 7, 1), torch.zeros(4, 7, 1))
    assert out.shape == (4, 7, 1)


def test_unbounded_specs_leave_inputs_unscaled_and_policies_see_them():
    """TorchRL's Unbounded spec carries a box of +-float32 max: read as bounds it would scale an
    observation to ~0 and a policy would not see its own state (PointMaze, before this test)."""
    from lrgp_torchrl.modules import bounds_of

    low, high = bounds_of(Unbounded(shape=(4,)))
    assert torch.isinf(low).all() and torch.isinf(high).all() and (low < 0).all()
    big = torch.finfo(torch.float32).max
    low, high = bounds_of(Bounded(torch.tensor([-big, 0.0]), torch.tensor([big, 1.0]), shape=(2,)))
    assert low.tolist() == [-math.inf, 0.0] and high.tolist() == [math.inf, 1.0]
    obs_spec, goal_spec = Unbounded(shape=(4,)), Bounded(-1.5, 1.5, shape=(2,))
    action_spec = Bounded(-1.0, 1.0, shape=(2,))
    for algo in ("sac", "td3"):
        agent = make_agent(algo, obs_spec, goal_spec, action_spec, hidden=(32, 32))
        goal = torch.zeros(8, 2)
        td = TensorDict(observation=torch.zeros(8, 4), desired_goal=goal, batch_size=[8])
        moved = TensorDict(observation=torch.full((8, 4), 1.0), desired_goal=goal, batch_size=[8])
        a, b = agent.act(td, explore=False)["action"], agent.act(moved, explore=False)["action"]
        assert (a - b).abs().max() > 1e-3, algo


def test_mlp_rejects_bad_bounds_and_inputs():
    with pytest.raises(ValueError, match="high < low"):
        GoalConditionedMLP(([1.0], [0.0]), ([0], [1]), 2)
    with pytest.raises(ValueError, match="equal length"):
        GoalConditionedMLP(([0, 0], [1]), ([0], [1]), 2)
    with pytest.raises(ValueError, match="hidden"):
        GoalConditionedMLP(([0], [1]), ([0], [1]), 2, hidden=())
    net = GoalConditionedMLP(([0, 0], [1, 1]), ([0], [1]), 2, hidden=(4,))
    with pytest.raises(ValueError, match="inputs of sizes"):
        net(torch.zeros(3, 1), torch.zeros(3, 1))


# --- building and acting -----------------------------------------------------------------------
HIGH_ALGOS = ["sac", "td3", "ddpg", "ddqn"]


def all_agents(env):
    yield "low-ddqn", low_agent(env, hidden=SMALL), env.action_spec
    for algo in HIGH_ALGOS:
        agent, proposer = make_high_agent(algo, obs_spec(env), env.goal_space, hidden=SMALL)
        yield f"high-{algo}", agent, agent.action_spec


@pytest.mark.parametrize("explore", [True, False])
def test_agents_act_in_spec_batched_and_unbatched(env, benv, explore):
    for label, agent, spec in all_agents(env):
        for td in (env.reset(), benv.reset()):
            out = agent.act(td.clone(), explore=explore)
            action = out["action"]
            assert action.shape == (*td.batch_size, *spec.shape), label
            assert spec.is_in(action), (label, action)


def test_agents_built_for_minigrid_match_the_thesis(env):
    low = low_agent(env)
    assert low.algorithm == "ddqn" and low.name == "low"
    assert low.loss_module.double_dqn and low.loss_module.delay_value
    assert low.loss_module.loss_function == "l2"
    assert float(low.loss_module.value_estimator.gamma) == 1.0
    widths = [m.out_features for m in low.greedy.module[0].module.net if isinstance(m, torch.nn.Linear)]
    assert widths == [128, 128, 128, 128, 3]
    assert low.optimizer.__class__.__name__ == "AdamW" and low.optimizer.defaults["lr"] == 3e-4
    assert low.target_updater.eps == pytest.approx(1 - 0.005)
    high, _ = make_high_agent("sac", obs_spec(env), env.goal_space)
    assert high.loss_module.fixed_alpha and float(high.loss_module._alpha) == 1.0
    assert high.loss_module.num_qvalue_nets == 2
    assert high.action_spec.space.low.tolist() == [0, 0] and high.action_spec.space.high.tolist() == [SIZE, SIZE]


def test_sac_for_pendulum_like_action_spec():
    spec = Bounded(-2.0, 2.0, (1,))
    obs = Bounded(torch.tensor([-math.pi, -8.0]), torch.tensor([math.pi, 8.0]), (2,))
    agent = make_agent("sac", obs, obs.clone(), spec, gamma=0.2, hidden=SMALL)
    td = TensorDict(observation=torch.rand(16, 2), desired_goal=torch.zeros(16, 2), batch_size=[16])
    for explore in (True, False):
        a = agent.act(td.clone(), explore=explore)["action"]
        assert a.shape == (16, 1) and spec.is_in(a)
    batch = fill_next_goal(make_batch(spec.rand((16,)), 16, obs_dim=2, goal_dim=2, done=False))
    losses = agent.update(batch)
    assert {"loss_actor", "loss_qvalue"} <= set(losses.keys())
    assert float(agent.loss_module.value_estimator.gamma) == pytest.approx(0.2)


def test_sac_greedy_is_deterministic_and_sampling_is_not(env, benv):
    agent, _ = make_high_agent("sac", obs_spec(env), env.goal_space, hidden=SMALL)
    td = benv.reset()
    a1 = agent.act(td.clone(), explore=False)["action"]
    a2 = agent.act(td.clone(), explore=False)["action"]
    s1 = agent.act(td.clone(), explore=True)["action"]
    s2 = agent.act(td.clone(), explore=True)["action"]
    assert torch.equal(a1, a2) and not torch.equal(s1, s2)


def test_act_rejects_mismatched_batch_size(env):
    agent = low_agent(env, hidden=SMALL)
    td = TensorDict(observation=torch.zeros(4, 3), desired_goal=torch.zeros(4, 2), batch_size=[])
    with pytest.raises(ValueError, match="batch_size"):
        agent.act(td)
    with pytest.raises(KeyError, match="desired_goal"):
        agent.act(TensorDict(observation=torch.zeros(3), batch_size=[]))


# --- errors ------------------------------------------------------------------------------------
def test_bad_algorithm_or_action_space_raise(env):
    with pytest.raises(ValueError, match=r"'ppo'.*Categorical"):
        make_agent("ppo", obs_spec(env), env.goal_spec, env.action_spec)
    with pytest.raises(ValueError, match=r"'ddqn'.*Bounded"):
        make_agent("ddqn", obs_spec(env), env.goal_spec, Bounded(0.0, 1.0, (2,)))
    for algo in ("sac", "td3", "ddpg"):
        with pytest.raises(ValueError, match=rf"'{algo}'.*Categorical"):
            make_agent(algo, obs_spec(env), env.goal_spec, env.action_spec)
    with pytest.raises(ValueError, match=r"'sac'.*Unbounded"):
        make_agent("sac", obs_spec(env), env.goal_spec, Unbounded((2,)))
    with pytest.raises(ValueError, match="unbatched"):
        make_agent("ddqn", Bounded(0.0, 1.0, (4, 3)), env.goal_spec, env.action_spec)
    with pytest.raises(TypeError, match="unknown option"):
        make_agent("ddqn", obs_spec(env), env.goal_spec, env.action_spec, policy_noise=0.1)
    continuous = Space(low=[-1.0, -1.0], high=[1.0, 1.0], discrete=False, tolerance=0.1)
    with pytest.raises(ValueError, match="discrete goal space"):
        action_spec_for("ddqn", continuous)
    with pytest.raises(ValueError, match="unknown algorithm"):
        action_spec_for("a2c", env.goal_space)


def test_onehot_action_spec_is_accepted_for_ddqn(env):
    agent = make_agent("ddqn", obs_spec(env), env.goal_spec, OneHot(3), hidden=SMALL)
    a = agent.act(env.reset())["action"]
    assert a.shape == (3,) and a.sum() == 1


def test_non_finite_loss_names_agent_and_update(env):
    agent = low_agent(env, hidden=SMALL)
    good = make_batch(torch.randint(0, 3, (8,)), 8)
    agent.update(good)
    bad = make_batch(torch.randint(0, 3, (8,)), 8, reward=torch.full((8, 1), float("nan")))
    with pytest.raises(RuntimeError, match=r"'low'.*update 2"):
        agent.update(bad)
    # with a delayed check (no host read per update) the failing update is still named
    agent = low_agent(env, hidden=SMALL, check_every=4)
    agent.update(good), agent.update(bad), agent.update(good)
    with pytest.raises(RuntimeError, match=r"'low'.*update 2"):
        agent.update(good)


# --- learning ----------------------------------------------------------------------------------
def first_param(agent):
    return next(p for p in agent.loss_module.parameters() if p.requires_grad)


@pytest.mark.parametrize("algo", ["ddqn", "sac", "td3", "ddpg"])
def test_update_lowers_the_loss_on_a_fixed_batch(env, algo):
    torch.manual_seed(0)
    if algo == "ddqn":
        agent = low_agent(env, hidden=(64, 64), lr=1e-3)
        batch = make_batch(torch.randint(0, 3, (32,)), 32)
        key = "loss"
    else:
        agent, proposer = make_high_agent(algo, obs_spec(env), env.goal_space, hidden=(64, 64), lr=1e-3)
        batch = make_batch(agent.action_spec.rand((32,)), 32)
        key = "loss_value" if algo == "ddpg" else "loss_qvalue"
    # terminal transitions: the critic regresses to the reward
    first = agent.update(batch.clone())[key].item()
    for _ in range(60):
        last = agent.update(batch.clone())[key].item()
    assert last < 0.5 * first, (algo, first, last)
    assert agent.update_count == 61


@pytest.mark.parametrize("update_path", ["fused", "lean", "stock"])
def test_target_network_moves_by_tau(env, update_path):
    agent = low_agent(env, hidden=SMALL, tau=0.1, update_path=update_path)
    loss = agent.loss_module
    src = loss.value_network_params.flatten_keys()
    tgt = loss.target_value_network_params.flatten_keys()
    key = next(k for k in src.keys() if k.endswith("weight"))
    before_src, before_tgt = src[key].detach().clone(), tgt[key].detach().clone()
    assert torch.equal(before_src, before_tgt)
    agent.update(make_batch(torch.randint(0, 3, (16,)), 16))
    after_src, after_tgt = src[key].detach(), tgt[key].detach()
    assert not torch.equal(after_src, before_src)
    assert torch.allclose(after_tgt, before_tgt + 0.1 * (after_src - before_tgt), atol=1e-7)


def test_ddqn_learns_the_right_q_ordering_on_a_bandit(env):
    """A 1-step bandit: in every state, action 1 gives 0, action 2 gives -1, action 0 gives -3."""
    torch.manual_seed(0)
    agent = low_agent(env, hidden=(64, 64), lr=3e-3)
    n_states = 8
    g = torch.Generator().manual_seed(3)
    obs = torch.randint(0, SIZE, (n_states, 3), generator=g).float()
    goal = torch.randint(0, SIZE, (n_states, 2), generator=g).float()
    obs, goal = obs.repeat_interleave(3, 0), goal.repeat_interleave(3, 0)
    action = torch.arange(3).repeat(n_states)
    reward = torch.tensor([-3.0, 0.0, -1.0])[action].unsqueeze(-1)
    batch = make_batch(action, 3 * n_states, reward=reward)
    batch["observation"], batch["desired_goal"] = obs, goal
    for _ in range(300):
        agent.update(batch.clone())
    td = agent.act(TensorDict(observation=obs[::3], desired_goal=goal[::3], batch_size=[n_states]), explore=False)
    q = td["action_value"]
    assert (td["action"] == 1).all()
    assert ((q[:, 1] > q[:, 2]) & (q[:, 2] > q[:, 0])).all()
    assert torch.allclose(q, torch.tensor([-3.0, 0.0, -1.0]).expand_as(q), atol=0.3)


def test_td3_delays_policy_updates(env):
    agent, _ = make_high_agent("td3", obs_spec(env), env.goal_space, hidden=SMALL)
    actor = agent.loss_module.actor_network_params.flatten_keys()
    key = next(k for k in actor.keys() if k.endswith("weight"))
    batch = make_batch(agent.action_spec.rand((16,)), 16)
    w0 = actor[key].detach().clone()
    agent.update(batch.clone())
    w1 = actor[key].detach().clone()
    agent.update(batch.clone())
    assert torch.equal(w0, w1) and not torch.equal(w1, actor[key].detach())


def test_update_fills_a_missing_next_goal(env):
    agent = low_agent(env, hidden=SMALL)
    batch = make_batch(torch.randint(0, 3, (8,)), 8)
    del batch["next", "desired_goal"]
    agent.update(batch)
    assert torch.equal(batch["next", "desired_goal"], batch["desired_goal"])


# --- epsilon -----------------------------------------------------------------------------------
def test_epsilon_zero_is_greedy_and_one_is_uniform(env):
    agent = low_agent(env, hidden=SMALL)
    n = 3000
    td = TensorDict(observation=torch.tensor([1.0, 2.0, 0.0]).expand(n, 3).clone(),
                    desired_goal=torch.tensor([3.0, 3.0]).expand(n, 2).clone(), batch_size=[n])
    greedy = agent.act(td.clone(), explore=False)["action"]
    agent.set_epsilon(0.0)
    assert agent.epsilon == 0.0
    assert torch.equal(agent.act(td.clone(), explore=True)["action"], greedy)
    agent.set_epsilon(1.0)
    counts = torch.bincount(agent.act(td.clone(), explore=True)["action"], minlength=3)
    assert (counts > n / 3 - 150).all() and (counts < n / 3 + 150).all(), counts
    agent.set_epsilon(0.5)  # half random: greedy action ~ 1/2 + 1/6 of the time
    frac = (agent.act(td.clone(), explore=True)["action"] == greedy).float().mean()
    assert abs(frac - 2 / 3) < 0.05
    with pytest.raises(ValueError, match="epsilon"):
        agent.set_epsilon(1.5)
    sac, _ = make_high_agent("sac", obs_spec(env), env.goal_space, hidden=SMALL)
    sac.set_epsilon(0.3)  # no-op
    assert sac.epsilon is None


def test_epsilon_schedule_exponential_matches_the_author():
    eps = EpsilonSchedule()
    assert eps(0) == pytest.approx(0.65)
    assert eps(1000) == pytest.approx(0.40, abs=0.005)
    assert eps(3000) == pytest.approx(0.19, abs=0.005)
    assert eps(5000) == pytest.approx(0.13, abs=0.005)
    assert eps(100000) == pytest.approx(0.1, abs=1e-6)


def test_epsilon_schedule_linear_and_validation():
    eps = EpsilonSchedule("linear", points=[(0, 1.0), (100, 0.5), (300, 0.1)])
    assert eps(0) == 1.0 and eps(50) == pytest.approx(0.75) and eps(200) == pytest.approx(0.3)
    assert eps(1000) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="unknown epsilon schedule"):
        EpsilonSchedule("cosine")
    with pytest.raises(ValueError, match="strictly increasing"):
        EpsilonSchedule("linear", points=[(10, 0.5), (5, 0.1)])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        EpsilonSchedule("linear", points=[(0, 1.5)])
    with pytest.raises(ValueError, match="decay"):
        EpsilonSchedule(decay=1.5)
    with pytest.raises(ValueError, match="start"):
        EpsilonSchedule(start=-0.1)
    with pytest.raises(ValueError, match="needs points"):
        EpsilonSchedule("linear")
    with pytest.raises(ValueError, match="episode"):
        EpsilonSchedule()(-1)


# --- checkpoints -------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["ddqn", "sac"])
def test_state_dict_round_trip_reproduces_outputs(env, benv, algo):
    def build(seed):
        torch.manual_seed(seed)
        if algo == "ddqn":
            return low_agent(env, hidden=SMALL)
        return make_high_agent(algo, obs_spec(env), env.goal_space, hidden=SMALL)[0]

    a = build(0)
    batch = make_batch(a.action_spec.rand((16,)), 16)
    for _ in range(3):
        a.update(batch.clone())
    a.set_epsilon(0.25)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    b = build(1)
    td = benv.reset()
    key = "action_value" if algo == "ddqn" else "action"

    def out(agent):
        return agent.act(td.clone(), explore=False)[key]

    assert not torch.equal(out(a), out(b))
    buf.seek(0)
    b.load_state_dict(torch.load(buf, weights_only=False))
    assert b.update_count == 3 and b.epsilon == a.epsilon
    assert torch.equal(out(a), out(b))
    # optimiser state and target networks too: the next update is the same
    torch.manual_seed(5)
    la = a.update(batch.clone())
    torch.manual_seed(5)
    lb = b.update(batch.clone())
    for k in la.keys():
        assert torch.equal(la[k], lb[k]), k
    assert torch.equal(first_param(a), first_param(b))


# --- goal proposer -----------------------------------------------------------------------------
@pytest.mark.parametrize("algo", HIGH_ALGOS)
def test_proposer_proposes_valid_cells(env, benv, algo):
    agent, proposer = make_high_agent(algo, obs_spec(env), env.goal_space, hidden=SMALL)
    for td in (env.reset(), benv.reset()):
        for explore in (True, False):
            goals = proposer.propose(td.clone(), explore=explore)
            assert goals.shape == (*td.batch_size, 2) and goals.dtype == torch.float32
            assert (goals == goals.floor()).all() and (goals >= 0).all() and (goals <= SIZE - 1).all()
    # the box edge [.., N] floors into the last cell
    if algo != "ddqn":
        edge = torch.tensor([[0.0, float(SIZE)], [SIZE - 0.01, 0.99]])
        assert proposer.action_to_goal(edge).tolist() == [[0, SIZE - 1], [SIZE - 1, 0]]


@pytest.mark.parametrize("algo", HIGH_ALGOS)
def test_goal_to_action_round_trips(env, algo):
    agent, proposer = make_high_agent(algo, obs_spec(env), env.goal_space, hidden=SMALL)
    cells = torch.cartesian_prod(torch.arange(SIZE), torch.arange(SIZE)).float()
    actions = proposer.goal_to_action(cells)
    assert agent.action_spec.is_in(actions)
    if algo == "ddqn":
        assert actions.dtype == torch.int64 and actions.shape == (SIZE * SIZE,)
        assert torch.equal(env.goal_space.from_index(actions), cells)
        assert actions.unique().numel() == SIZE * SIZE
    else:
        assert actions.dtype == torch.float32 and actions.shape == cells.shape
        assert torch.equal(env.goal_space.to_point(actions), cells)
    assert torch.equal(proposer.action_to_goal(actions), cells)
    # the loss accepts these actions as they are
    batch = make_batch(actions, actions.shape[0])
    agent.update(batch)
    with pytest.raises(ValueError, match="integer cells"):
        proposer.goal_to_action(torch.tensor([[SIZE, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        proposer.goal_to_action(torch.zeros(4, 3))


def test_proposer_for_a_continuous_goal_space():
    space = Space(low=[-math.pi, -8.0], high=[math.pi, 8.0], discrete=False, tolerance=[0.15, 1.0], angle_dims=(0,))
    obs = Bounded(torch.tensor([-math.pi, -8.0]), torch.tensor([math.pi, 8.0]), (2,))
    agent, proposer = make_high_agent("sac", obs, space, hidden=SMALL)
    td = TensorDict(observation=torch.zeros(5, 2), desired_goal=torch.zeros(5, 2), batch_size=[5])
    goals = proposer.propose(td)
    assert goals.shape == (5, 2) and (goals >= space.low).all() and (goals <= space.high).all()
    g = torch.tensor([[0.5, -3.0]])
    assert torch.equal(proposer.goal_to_action(g), g)


def test_proposer_rejects_an_agent_for_another_space(env):
    agent = make_agent("sac", obs_spec(env), env.goal_spec, Bounded(0.0, 3.0, (2,)), hidden=SMALL)
    with pytest.raises(ValueError, match="goal space proposals need"):
        GoalProposer(agent, env.goal_space)
