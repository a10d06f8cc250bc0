"""Time one agent update (batch 256, thesis networks 4 x 128) for DDQN and SAC.

Settings compared, each an :class:`lrgp_torchrl.modules.Agent` built by ``make_agent``:

- ``stock``: the plain stock pipeline (``AdamW`` default, ``SoftUpdate.step``);
- ``lean``: the stock loss module with a fused AdamW and one foreach soft update (``update_path="lean"``);
- ``lean+novmap`` (SAC only): ``lean`` with ``deactivate_vmap=True`` on the stock SACLoss;
- ``fused``: the default: ``lean`` plus the fused loss arithmetic of
  ``lrgp_torchrl.modules.fused`` (same losses and gradients, fewer and larger ops, gradients
  written by hand instead of through autograd);
- ``fused+compile``: ``fused`` with its arithmetic handed to ``torch.compile`` (``compile=True``);
- ``stock+compile``: ``lean`` plus ``torch.compile`` of the stock loss forward and backward
  (``compile=True, update_path="lean"``);
- ``stock+compile+simd1``: the same with inductor's C++ vectorisation off (``cpp.simdlen=1``);
- ``raw``: the same arithmetic in plain PyTorch with autograd (no TensorDict, no loss module).

Agents: ``ddqn``, ``sac`` (fixed alpha, the thesis's), ``sac-learned-alpha`` (automatic entropy
tuning, the continuous envs' default) and ``sac-terminal`` (fixed alpha on batches whose every
transition is terminal: LRGP's Monte Carlo high level, Section 4.3.2, whose fused update needs no
next-state actor or target critics).

Usage: ``python benchmarks/update_speed.py [--threads 1 2] [--iters 50] [--rounds 5] [--no-compile]
[--algorithms ddqn sac sac-learned-alpha sac-terminal] [--settings fused fused+compile ...]``
"""
from __future__ import annotations

import argparse
import copy
import os
import sys
import time

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torch import nn  # noqa: E402
from torchrl.data import Bounded, Categorical  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from lrgp_torchrl.modules import make_agent  # noqa: E402
from lrgp_torchrl.utils import describe_machine  # noqa: E402

B, N = 256, 15
OBS = Bounded(torch.zeros(3), torch.tensor([N - 1.0, N - 1.0, 3.0]), (3,))
GOAL = Bounded(torch.zeros(2), torch.full((2,), N - 1.0), (2,))
ACTIONS = {"ddqn": Categorical(3), "sac": Bounded(torch.zeros(2), torch.full((2,), float(N)), (2,))}
#: agents benchmarked: name -> (make_agent algorithm, extra make_agent kwargs)
AGENTS = {"ddqn": ("ddqn", {}), "sac": ("sac", {}), "sac-learned-alpha": ("sac", {"fixed_alpha": False}),
          "sac-terminal": ("sac", {})}
#: agents whose batches are all terminal
ALL_TERMINAL = {"sac-terminal"}


def make_batch(algorithm: str, generator: torch.Generator, all_terminal: bool = False) -> TensorDict:
    def rand(*shape, high=N - 1.0):
        return torch.rand(*shape, generator=generator) * high

    done = torch.rand(B, 1, generator=generator) < 0.2
    if all_terminal:
        done = torch.ones_like(done)
    return TensorDict({
        "observation": rand(B, 3), "desired_goal": rand(B, 2), "action": ACTIONS[algorithm].rand((B,)),
        "next": {"observation": rand(B, 3), "desired_goal": rand(B, 2), "reward": -torch.ones(B, 1),
                 "done": done, "terminated": done.clone()},
    }, [B])


def time_blocks(steps: dict, iters: int, rounds: int) -> dict:
    """Best-of-``rounds`` ms per call of each step, the steps interleaved round by round so that
    load from other processes on a shared machine hits them alike."""
    best = {k: float("inf") for k in steps}
    for _ in range(rounds):
        for k, step in steps.items():
            t = time.perf_counter()
            for _ in range(iters):
                step()
            best[k] = min(best[k], (time.perf_counter() - t) / iters * 1e3)
    return best


def raw_update(algorithm: str, batch: TensorDict):
    """The arithmetic of one update in plain PyTorch (same shapes, fused AdamW, foreach lerp)."""
    def mlp(i, o):
        layers, w = [], i
        for h in (128,) * 4:
            layers += [nn.Linear(w, h), nn.ReLU()]
            w = h
        return nn.Sequential(*layers, nn.Linear(w, o))

    obs = torch.cat([batch["observation"], batch["desired_goal"]], -1)
    nobs = torch.cat([batch["next", "observation"], batch["next", "desired_goal"]], -1)
    r, d = batch["next", "reward"], batch["next", "terminated"]
    if algorithm == "ddqn":
        q = mlp(5, 3)
        qt = copy.deepcopy(q)
        a = batch["action"].unsqueeze(-1)
        nets, targets = [q], [qt]

        def loss():
            with torch.no_grad():
                na = q(nobs).argmax(-1, keepdim=True)
                y = r + (~d) * qt(nobs).gather(-1, na)
            return (q(obs).gather(-1, a) - y).pow(2).mean()
    else:
        actor, q1, q2 = mlp(5, 4), mlp(7, 1), mlp(7, 1)
        q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
        a = batch["action"]
        nets, targets = [actor, q1, q2], [q1t, q2t]
        low, scale = 0.0, N / 2

        def sample(x):
            loc, s = actor(x).chunk(2, -1)
            s = nn.functional.softplus(s) + 1e-4
            u = loc + s * torch.randn_like(loc)
            t = torch.tanh(u)
            logp = (torch.distributions.Normal(loc, s).log_prob(u) - torch.log1p(-t.pow(2) + 1e-6)).sum(-1, keepdim=True)
            return low + (t + 1) * scale, logp

        def loss():
            with torch.no_grad():
                na, nlp = sample(nobs)
                xa = torch.cat([nobs, na], -1)
                y = r + (~d) * (torch.minimum(q1t(xa), q2t(xa)) - nlp)
            xa = torch.cat([obs, a], -1)
            lq = (q1(xa) - y).pow(2).mean() + (q2(xa) - y).pow(2).mean()
            pa, lp = sample(obs)
            xp = torch.cat([obs, pa], -1)
            for p in (*q1.parameters(), *q2.parameters()):
                p.requires_grad_(False)
            la = (lp - torch.minimum(q1(xp), q2(xp))).mean()
            for p in (*q1.parameters(), *q2.parameters()):
                p.requires_grad_(True)
            return lq + la

    params = [p for n in nets for p in n.parameters()]
    opt = torch.optim.AdamW(params, lr=3e-4, fused=True)
    src = [p for n in nets[-len(targets):] for p in n.parameters()]
    tgt = [p for n in targets for p in n.parameters()]

    def step():
        opt.zero_grad(set_to_none=True)
        loss().backward()
        opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(tgt, src, 0.005)

    return step


SETTINGS = {
    "stock": dict(update_path="stock"),
    "lean": dict(update_path="lean"),
    "lean+novmap": dict(deactivate_vmap=True, update_path="lean"),
    "fused": dict(),
    "fused+compile": dict(compile=True),
    "stock+compile": dict(compile=True, update_path="lean"),
    "stock+compile+simd1": dict(compile={"options": {"cpp.simdlen": 1}}, update_path="lean"),
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--iters", type=int, default=50, help="updates per timed block")
    parser.add_argument("--rounds", type=int, default=5, help="timed blocks per setting (best is kept)")
    parser.add_argument("--algorithms", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile settings (slow to build)")
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS),
                        help="the settings to time (stock is always timed: the ratios are to it)")
    args = parser.parse_args(argv)
    rows = []
    # every agent of a thread count is timed in one interleaved pool, so that rows of different
    # algorithms compare (sac against sac-terminal); compiled agents share one code object each
    # (the fused class's or the stock loss's), so dynamo's recompile limit (8 entries, past which
    # it runs eagerly) is raised to hold them all
    torch._dynamo.config.recompile_limit = 64
    for threads in args.threads:
        torch.set_num_threads(threads)
        torch._dynamo.reset()
        steps, build = {}, {}
        for name in args.algorithms:
            algorithm, agent_kw = AGENTS[name]
            batch = make_batch(algorithm, torch.Generator().manual_seed(0), all_terminal=name in ALL_TERMINAL)
            for setting, kw in SETTINGS.items():
                if setting != "stock" and setting not in args.settings:
                    continue
                if setting == "lean+novmap" and algorithm != "sac":
                    continue
                if "compile" in setting and args.no_compile:
                    continue
                torch.manual_seed(0)
                agent = make_agent(algorithm, OBS, GOAL, ACTIONS[algorithm], **agent_kw, **kw)
                t0 = time.perf_counter()
                for _ in range(3):  # warm-up (compiles)
                    agent.update(batch)
                build[name, setting] = time.perf_counter() - t0
                steps[name, setting] = (lambda a, b: lambda: a.update(b))(agent, batch)
                print(f"  threads={threads} {name} {setting}: warm-up {build[name, setting]:.1f} s", file=sys.stderr, flush=True)
            torch.manual_seed(0)
            if not agent_kw:  # the raw arithmetic has a fixed alpha (and bootstraps: autograd's usual path)
                steps[name, "raw"], build[name, "raw"] = raw_update(algorithm, batch), 0.0
        for (name, setting), ms in time_blocks(steps, args.iters, args.rounds).items():
            rows.append((threads, name, setting, ms, build[name, setting]))
    print(f"\none update, batch {B}, hidden 4x128, {describe_machine()}, "
          f"best of {args.rounds} interleaved blocks of {args.iters}")
    print(f"{'threads':>7} {'algo':>17} {'setting':>19} {'ms/update':>10} {'vs stock':>9} {'warm-up s':>10}")
    stock = {(t, a): ms for t, a, s, ms, _ in rows if s == "stock"}
    for t, a, s, ms, b in rows:
        print(f"{t:>7} {a:>17} {s:>19} {ms:>10.3f} {stock[(t, a)] / ms:>8.2f}x {b:>10.1f}")


if __name__ == "__main__":
    main()
