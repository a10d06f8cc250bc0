"""The fused update arithmetic (lrgp_torchrl.modules.fused) equals the stock TorchRL losses."""
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, OneHot

from lrgp_torchrl.modules import make_agent
from lrgp_torchrl.modules.fused import FusedDDQN, FusedSAC, fused_update

N = 7
OBS = Bounded(torch.zeros(3), torch.tensor([N - 1.0, N - 1.0, 3.0]), (3,))
GOAL = Bounded(torch.zeros(2), torch.full((2,), N - 1.0), (2,))
GRID_GOALS = Bounded(torch.zeros(2), torch.full((2,), float(N)), (2,))
TORQUE = Bounded(-2 * torch.ones(1), 2 * torch.ones(1), (1,))
SMALL = (32, 32, 32)


def batch_for(action_spec, n=64, seed=0, all_terminal=False):
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(n, 1, generator=g) < 0.3
    if all_terminal:  # LRGP's Monte Carlo high level: every transition terminal
        terminated = torch.ones_like(terminated)
    return TensorDict({
        "observation": torch.rand(n, 3, generator=g) * (N - 1), "desired_goal": torch.rand(n, 2, generator=g) * (N - 1),
        "action": action_spec.rand((n,)),
        "next": {"observation": torch.rand(n, 3, generator=g) * (N - 1), "desired_goal": torch.rand(n, 2, generator=g),
                 "reward": -torch.randint(0, 3, (n, 1), generator=g).float(), "done": terminated.clone(),
                 "terminated": terminated},
    }, [n])


CASES = [("ddqn", Categorical(3)), ("ddqn", OneHot(3)), ("sac", GRID_GOALS), ("sac", TORQUE)]
#: SAC with a learned alpha (automatic entropy tuning), alpha started away from 1
LEARNED = dict(fixed_alpha=False, alpha=0.3)


@pytest.mark.parametrize("all_terminal", [False, True], ids=["mixed", "all-terminal"])
@pytest.mark.parametrize("gamma", [1.0, 0.9])
@pytest.mark.parametrize("algo,action_spec,kwargs", [c + ({},) for c in CASES] + [("sac", TORQUE, LEARNED),
                                                                                 ("sac", GRID_GOALS, LEARNED)],
                         ids=["ddqn-categorical", "ddqn-onehot", "sac-goals", "sac-torque", "sac-torque-learned-alpha",
                              "sac-goals-learned-alpha"])
def test_fused_losses_and_gradients_equal_the_stock_loss(algo, action_spec, kwargs, gamma, all_terminal):
    torch.manual_seed(0)
    agent = make_agent(algo, OBS, GOAL, action_spec, hidden=SMALL, gamma=gamma, **kwargs)
    fused = fused_update(agent.loss_module)
    assert isinstance(fused, FusedDDQN if algo == "ddqn" else FusedSAC) and agent.fused
    # nudge the targets away from the online networks so that target and online passes differ
    with torch.no_grad():
        for t in agent._foreach[0]:
            t.add_(0.05 * torch.randn_like(t))
    batch = batch_for(action_spec, all_terminal=all_terminal)
    params = [p for p in agent.loss_module.parameters() if p.requires_grad]
    torch.manual_seed(1)
    stock = agent.loss_module(batch.clone())
    stock_total = sum(v for k, v in stock.items() if k.startswith("loss"))
    stock_grads = torch.autograd.grad(stock_total, params, allow_unused=True)
    for p in params:
        p.grad = None
    calls = []
    # record whether the update bootstrapped (all-terminal batches need not)
    compute = fused._compute
    fused._compute = lambda *a: calls.append(a[-1]) or compute(*a)
    torch.manual_seed(1)
    losses, total = fused(batch.clone())
    assert calls == [not all_terminal]
    if kwargs.get("fixed_alpha") is False:
        assert "loss_alpha" in losses.keys() and agent.loss_module.log_alpha in params
    for key in losses.keys():
        if key in stock.keys():
            torch.testing.assert_close(losses[key], stock[key].detach(), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(total, stock_total.detach(), rtol=1e-5, atol=1e-5)
    for p, g in zip(params, stock_grads):
        expected = torch.zeros_like(p) if g is None else g
        got = torch.zeros_like(p) if p.grad is None else p.grad
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-6)


def test_fused_sac_critic_only_step_leaves_the_actor_alone():
    """``with_actor=False`` (a delayed policy step): the critics get the gradient of the critic
    loss alone, the actor none; gradients already in ``.grad`` are accumulated into."""
    torch.manual_seed(0)
    agent = make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL)
    batch = batch_for(GRID_GOALS)
    loss = agent.loss_module
    critic = [p for p in loss.qvalue_network_params.values(True, True) if p.requires_grad]
    actor = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    torch.manual_seed(1)
    expected = torch.autograd.grad(loss(batch.clone())["loss_qvalue"], critic)
    torch.manual_seed(1)
    losses, total = agent._fused(batch.clone(), with_actor=False)
    torch.testing.assert_close(total, losses["loss_qvalue"])
    assert all(p.grad is None for p in actor)
    for p, g in zip(critic, expected):
        torch.testing.assert_close(p.grad, g, rtol=1e-4, atol=1e-6)
    torch.manual_seed(1)
    agent._fused(batch.clone(), with_actor=False)
    for p, g in zip(critic, expected):
        torch.testing.assert_close(p.grad, 2 * g, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("algo,action_spec,kwargs", [CASES[0] + ({},), CASES[2] + ({},), ("sac", TORQUE, LEARNED)],
                         ids=["ddqn", "sac", "sac-learned-alpha"])
def test_fused_and_stock_agents_train_to_the_same_parameters(algo, action_spec, kwargs):
    agents = []
    for fused in (True, False):
        torch.manual_seed(0)
        agents.append(make_agent(algo, OBS, GOAL, action_spec, hidden=SMALL, gamma=0.95, update_path="fused" if fused else "lean", **kwargs))
    assert agents[0].fused and not agents[1].fused
    for step in range(200):  # long enough for a systematic gradient difference to show under Adam
        for agent in agents:
            torch.manual_seed(step)
            agent.update(batch_for(action_spec, seed=step))
    for (k, a), (_, b) in zip(agents[0].state_dict().items(), agents[1].state_dict().items()):
        if isinstance(a, torch.Tensor):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=f"{algo}: {k} differs")


def test_fused_follows_a_loaded_state_dict():
    torch.manual_seed(0)
    a = make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL)
    torch.manual_seed(1)
    b = make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL)
    b.load_state_dict(a.state_dict())
    batch = batch_for(GRID_GOALS)
    out = []
    for agent in (a, b):
        torch.manual_seed(3)
        out.append(agent.update(batch.clone())["loss_qvalue"])
    torch.testing.assert_close(out[0], out[1])


def test_settings_outside_the_fused_arithmetic_fall_back_to_the_stock_loss():
    for algo in ("td3", "ddpg"):
        assert not make_agent(algo, OBS, GOAL, GRID_GOALS, hidden=SMALL).fused
    assert not make_agent("ddqn", OBS, GOAL, Categorical(3), hidden=SMALL, loss_function="smooth_l1").fused
    assert make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL, fixed_alpha=False).fused  # learned alpha: fused
    assert not make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL, skip_done_states=True).fused
    assert not make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL, update_path="stock").fused
    assert not make_agent("ddqn", OBS, GOAL, Categorical(3), hidden=SMALL, compile=True, update_path="lean").fused


def test_fused_update_refuses_what_it_does_not_handle_naming_the_setting():
    from torchrl.objectives import SACLoss

    agent = make_agent("sac", OBS, GOAL, TORQUE, hidden=SMALL)
    loss = agent.loss_module
    summed = SACLoss(loss.actor_network, loss.qvalue_network, num_qvalue_nets=2, loss_function="l2",
                     action_spec=TORQUE, reduction="sum")
    summed.make_value_estimator(gamma=0.9)
    with pytest.raises(ValueError, match="reduction='sum'"):
        fused_update(summed)
    keyed = SACLoss(loss.actor_network, loss.qvalue_network, num_qvalue_nets=2, loss_function="l2",
                    action_spec=TORQUE)
    keyed.make_value_estimator(gamma=0.9)
    keyed.set_keys(reward="my_reward")
    with pytest.raises(ValueError, match="tensor_keys.*reward"):
        fused_update(keyed)
    bounded = SACLoss(loss.actor_network, loss.qvalue_network, num_qvalue_nets=2, loss_function="l2",
                      action_spec=TORQUE, fixed_alpha=False, min_alpha=0.01, max_alpha=10.0)
    bounded.make_value_estimator(gamma=0.9)
    with pytest.raises(ValueError, match="min_alpha"):
        fused_update(bounded)


def test_the_fallback_to_the_stock_loss_is_logged_once(caplog):
    from lrgp_torchrl.modules import agents

    agents._logged_fallbacks.discard("skip_done_states=True")
    with caplog.at_level("INFO", logger="lrgp_torchrl"):
        for _ in range(3):
            assert not make_agent("sac", OBS, GOAL, TORQUE, hidden=SMALL, skip_done_states=True).fused
    lines = [r for r in caplog.records if "skip_done_states=True" in r.getMessage()]
    assert len(lines) == 1 and lines[0].levelname == "WARNING" and "stock SACLoss" in lines[0].getMessage()


@pytest.mark.parametrize("explore", [True, False])
@pytest.mark.parametrize("batch", [(), (1,), (9,)])
@pytest.mark.parametrize("algo,action_spec", [CASES[0], CASES[2], CASES[3]], ids=["ddqn", "sac-goals", "sac-torque"])
def test_fast_acting_draws_the_stock_policies_actions(algo, action_spec, batch, explore):
    torch.manual_seed(0)
    agent = make_agent(algo, OBS, GOAL, action_spec, hidden=SMALL)
    agent.set_epsilon(0.5)
    assert agent._fast_act
    g = torch.Generator().manual_seed(2)
    obs, goal = torch.rand(*batch, 3, generator=g) * (N - 1), torch.rand(*batch, 2, generator=g) * (N - 1)
    actions, tds = [], []
    for fast in (True, False):
        agent._fast_act = fast
        torch.manual_seed(7)
        tds.append(agent.act(TensorDict(observation=obs, desired_goal=goal, batch_size=batch), explore))
        actions.append(tds[-1]["action"])
    # the same entries as the stock modules write (action values / distribution parameters)
    assert set(tds[0].keys()) == set(tds[1].keys())
    for key in tds[1].keys():
        torch.testing.assert_close(tds[0][key], tds[1][key])
    assert actions[0].shape == actions[1].shape == (*batch, *action_spec.shape)
    assert actions[0].dtype == actions[1].dtype
    torch.testing.assert_close(actions[0], actions[1])
    assert action_spec.is_in(actions[0].reshape(-1, *action_spec.shape)[0])


@pytest.mark.parametrize("algo,action_spec", [CASES[0], CASES[2]], ids=["ddqn", "sac"])
def test_compiled_fused_update_trains_to_the_eager_parameters(algo, action_spec):
    """``compile=True`` hands the fused arithmetic to ``torch.compile``: same losses, same training.
    Two agents of different initial parameters share one compiled graph (the parameters are its
    inputs, not constants baked into it): each must train as its eager twin does."""
    for seed in (0, 1):
        agents = []
        for compile in (True, False):
            torch.manual_seed(seed)
            agents.append(make_agent(algo, OBS, GOAL, action_spec, hidden=SMALL, gamma=0.95, compile=compile))
        assert all(a.fused for a in agents) and agents[0].compiled and not agents[1].compiled
        losses = []
        for step in range(20):  # the parameters change between calls: the compiled code must read them anew
            for agent in agents:
                torch.manual_seed(step)
                losses.append(agent.update(batch_for(action_spec, seed=step)))
        for a, b in zip(losses[0::2], losses[1::2]):
            for key in b.keys():
                torch.testing.assert_close(a[key], b[key], rtol=1e-4, atol=1e-5)
        for (k, a), (_, b) in zip(agents[0].state_dict().items(), agents[1].state_dict().items()):
            if isinstance(a, torch.Tensor):
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=f"{algo}, seed {seed}: {k} differs")


def test_compile_auto_compiles_where_a_cpp_compiler_is_present(monkeypatch):
    """``compile=None`` (auto) compiles only where inductor finds a C++ compiler."""
    from lrgp_torchrl.modules import fused

    with monkeypatch.context() as m:
        m.setenv("PATH", "/nonexistent")
        m.delenv("CXX", raising=False)
        assert fused.compiler_available() is None and fused.resolve_compile(None) is False
        m.setenv("CXX", "/bin/sh")  # any executable named by $CXX counts
        assert fused.compiler_available() == "/bin/sh"
    monkeypatch.setattr(fused, "compiler_available", lambda: None)
    assert not make_agent("ddqn", OBS, GOAL, Categorical(3), hidden=SMALL, compile=None).compiled
    monkeypatch.setattr(fused, "compiler_available", lambda: "/usr/bin/g++")
    assert make_agent("ddqn", OBS, GOAL, Categorical(3), hidden=SMALL, compile=None).compiled
    assert make_agent("ddqn", OBS, GOAL, Categorical(3), hidden=SMALL, compile=True).compiled


@pytest.mark.parametrize("fused_", [True, False], ids=["fused", "stock"])
def test_a_failed_compile_falls_back_to_the_eager_update(monkeypatch, caplog, fused_, tmp_path):
    """A build that fails (here: a compiler that raises) warns once and trains exactly as eager
    (the fused update first tries to build a stored compiled function: that fails too)."""
    from lrgp_torchrl.modules import fused
    from lrgp_torchrl.utils import compile_cache

    monkeypatch.setenv(compile_cache.ENV, str(tmp_path))  # empty: nothing stored to load

    def broken_compile(fn, **kwargs):
        def build_fails(*args, **kw):
            raise RuntimeError("InvalidCxxCompiler: no working C++ compiler found")
        return build_fails

    monkeypatch.setattr(fused.torch, "compile", broken_compile)
    agents = []
    for compile in (True, False):
        torch.manual_seed(0)
        agents.append(make_agent("sac", OBS, GOAL, GRID_GOALS, hidden=SMALL, compile=compile, update_path="fused" if fused_ else "lean"))
    with caplog.at_level("WARNING", logger="lrgp_torchrl.modules.fused"):
        for step in range(3):
            for agent in agents:
                torch.manual_seed(step)
                agent.update(batch_for(GRID_GOALS, seed=step))
    warnings = [r for r in caplog.records if "torch.compile failed" in r.getMessage()]
    assert len(warnings) == 1 and "InvalidCxxCompiler" in warnings[0].getMessage()
    for (k, a), (_, b) in zip(agents[0].state_dict().items(), agents[1].state_dict().items()):
        if isinstance(a, torch.Tensor):
            torch.testing.assert_close(a, b, rtol=0, atol=0, msg=k)


def test_safe_tanh_is_torchrls_safetanh_noeps():
    from torchrl.modules.distributions.utils import safetanh_noeps

    from lrgp_torchrl.modules.fused import safe_tanh

    u = torch.cat([torch.randn(1000) * 5, torch.tensor([0.0, 20.0, -20.0, 1e4, -1e4])])
    for dtype in (torch.float32, torch.float64):
        assert torch.equal(safe_tanh(u.to(dtype)), safetanh_noeps(u.to(dtype)))
