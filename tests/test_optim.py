"""FusedAdamWStep: the fused AdamW kernel called without Optimizer.step's Python, bitwise the
optimiser's own step, and the optimiser's own step wherever it is not covered."""
import copy

import pytest
import torch
from tensordict import TensorDict

from lrgp_torchrl.envs import make_env
from lrgp_torchrl.modules import make_agent, make_high_agent
from lrgp_torchrl.modules.optim import FusedAdamWStep


def _net_and_opt(seed=0, **opt_kwargs):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(7, 32), torch.nn.ReLU(), torch.nn.Linear(32, 32), torch.nn.ReLU(),
                              torch.nn.Linear(32, 3))
    kwargs = {"lr": 3e-4, "weight_decay": 0.01, "fused": True, **opt_kwargs}
    return net, torch.optim.AdamW(net.parameters(), **kwargs)


def _train(net, opt, zero_grad, step, n, seed=1):
    g = torch.Generator().manual_seed(seed)
    for _ in range(n):
        zero_grad()
        net(torch.randn(16, 7, generator=g)).pow(2).mean().backward()
        step()


def _twins(n):
    """Two equal networks trained ``n`` steps on the same batches: ``a`` through its optimiser's own
    step, ``b`` through FusedAdamWStep. Returns ``(net_a, opt_a, net_b, opt_b, fast)``."""
    net_a, opt_a = _net_and_opt()
    net_b, opt_b = _net_and_opt()
    fast = FusedAdamWStep(opt_b)
    _train(net_a, opt_a, lambda: opt_a.zero_grad(set_to_none=True), opt_a.step, n)
    _train(net_b, opt_b, fast.zero_grad, fast.step, n)
    return net_a, opt_a, net_b, opt_b, fast


def _same_state(a, b):
    sa, sb = a.state_dict()["state"], b.state_dict()["state"]
    return sa.keys() == sb.keys() and all(torch.equal(sa[k][n], sb[k][n]) for k in sa for n in sa[k])


def test_it_is_bitwise_the_optimizers_own_step():
    net_a, opt_a, net_b, opt_b, fast = _twins(50)
    assert fast.covered()
    assert all(torch.equal(p, q) for p, q in zip(net_a.parameters(), net_b.parameters()))
    assert _same_state(opt_a, opt_b)
    assert float(opt_b.state[next(net_b.parameters())]["step"]) == 50
    assert fast._lists is not None  # the direct call ran (after the optimiser's own first step)


def test_it_follows_a_loaded_state_and_changed_hyperparameters():
    net_a, opt_a, net_b, opt_b, fast = _twins(20)
    # a resume: the optimiser gets new moment tensors from a checkpoint (here: one taken earlier)
    net_c, opt_c = _net_and_opt()
    _train(net_c, opt_c, lambda: opt_c.zero_grad(set_to_none=True), opt_c.step, 5, seed=7)
    for opt in (opt_a, opt_b):
        opt.load_state_dict(copy.deepcopy(opt_c.state_dict()))  # (its tensors would be shared otherwise)
        opt.param_groups[0]["lr"] = 1e-3
    _train(net_a, opt_a, lambda: opt_a.zero_grad(set_to_none=True), opt_a.step, 20, seed=2)
    _train(net_b, opt_b, fast.zero_grad, fast.step, 20, seed=2)
    assert all(torch.equal(p, q) for p, q in zip(net_a.parameters(), net_b.parameters()))
    assert _same_state(opt_a, opt_b)


def test_a_parameter_without_a_gradient_is_left_alone_as_by_the_optimiser():
    net_a, opt_a, net_b, opt_b, fast = _twins(3)
    frozen_a, frozen_b = net_a[0].bias, net_b[0].bias
    before = frozen_b.detach().clone()
    for net, opt, zero, step in ((net_a, opt_a, lambda: opt_a.zero_grad(set_to_none=True), opt_a.step),
                                 (net_b, opt_b, fast.zero_grad, fast.step)):
        x = torch.randn(16, 7, generator=torch.Generator().manual_seed(3))
        zero()
        net(x).pow(2).mean().backward()
        (frozen_a if net is net_a else frozen_b).grad = None
        step()
    assert torch.equal(frozen_b, before)
    assert all(torch.equal(p, q) for p, q in zip(net_a.parameters(), net_b.parameters()))
    assert _same_state(opt_a, opt_b)


@pytest.mark.parametrize("case", ["hook", "not_fused", "adam", "amsgrad", "two_groups"])
def test_what_it_does_not_cover_goes_through_the_optimizer(case):
    if case == "adam":
        torch.manual_seed(0)
        net = torch.nn.Linear(7, 3)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3, fused=True)
    elif case == "two_groups":
        torch.manual_seed(0)
        net = torch.nn.Linear(7, 3)
        opt = torch.optim.AdamW([{"params": [net.weight]}, {"params": [net.bias], "lr": 1e-2}], fused=True)
    else:
        net, opt = _net_and_opt(**({"fused": False} if case == "not_fused" else {"amsgrad": True} if case == "amsgrad"
                                   else {}))
    calls = []
    if case == "hook":
        opt.register_step_post_hook(lambda *a: calls.append(1))
    fast = FusedAdamWStep(opt)
    assert not fast.covered()
    for _ in range(3):
        fast.zero_grad()
        net(torch.ones(4, 7)).sum().backward()
        fast.step()
    if case == "hook":
        assert calls == [1, 1, 1]
    assert fast._lists is None  # never the direct call
    assert all(float(s["step"]) == 3 for s in opt.state.values())


def test_agents_step_through_it_and_match_the_stock_optimizer_step():
    env = make_env("minigrid_empty", size=5, seed=0)
    obs = env.observation_spec["observation"]
    pairs = []
    for _ in range(2):
        torch.manual_seed(0)
        low = make_agent("ddqn", obs, env.goal_spec, env.action_spec, name="low", hidden=(32, 32))
        high, _ = make_high_agent("sac", obs, env.goal_space, hidden=(32, 32))
        pairs.append((low, high))
    for agent in pairs[1]:
        agent._opt_step = None  # the second pair steps through the optimiser itself
    g = torch.Generator().manual_seed(0)
    batches = []
    for _ in range(6):
        done = torch.rand(32, 1, generator=g) < 0.3
        goal = torch.randint(0, 5, (32, 2), generator=g).float()
        batches.append(TensorDict({
            "observation": torch.randint(0, 5, (32, 3), generator=g).float(), "desired_goal": goal,
            "next": {"observation": torch.randint(0, 5, (32, 3), generator=g).float(), "desired_goal": goal,
                     "reward": -torch.randint(0, 4, (32, 1), generator=g).float(), "done": done,
                     "terminated": done.clone()}}, [32]))
    low_actions = torch.randint(0, 3, (32,), generator=g)
    high_actions = torch.rand(32, 2, generator=g) * 5
    for low, high in pairs:
        torch.manual_seed(1)  # SAC's noise: the same draws for both pairs
        for batch in batches:
            low.update(batch.clone().set("action", low_actions))
            high.update(batch.clone().set("action", high_actions))
    for fast, stock in zip(*pairs):
        assert fast._opt_step is not None and fast._opt_step._lists is not None
        assert all(torch.equal(p, q) for p, q in zip(fast.loss_module.parameters(), stock.loss_module.parameters()))
        assert _same_state(fast.optimizer, stock.optimizer)
