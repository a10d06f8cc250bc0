"""Time one agent update (batch 256, thesis networks 4 x 128) for DDQN and SAC.

Settings compared, each an :class:`lrgp_torchrl.modules.Agent` built by ``make_agent``:

- ``stock``: the plain stock pipeline (``AdamW`` default, ``SoftUpdate.step``);
- ``lean``: the default (fused AdamW, one foreach soft update);
- ``lean+novmap`` (SAC only): ``deactivate_vmap=True`` on the stock SACLoss;
- ``compile``: ``lean`` plus ``torch.compile`` of the loss forward and backward;
- ``raw``: the same arithmetic in plain PyTorch (no TensorDict, no loss module), a floor.

Usage: ``python benchmarks/update_speed.py [--threads 1 2] [--iters 200] [--no-compile]``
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

B, N = 256, 15
OBS = Bounded(torch.zeros(3), torch.tensor([N - 1.0, N - 1.0, 3.0]), (3,))
GOAL = Bounded(torch.zeros(2), torch.full((2,), N - 1.0), (2,))
ACTIONS = {"ddqn": Categorical(3), "sac": Bounded(torch.zeros(2), torch.full((2,), float(N)), (2,))}


def make_batch(algorithm: str, generator: torch.Generator) -> TensorDict:
    def rand(*shape, high=N - 1.0):
        return torch.rand(*shape, generator=generator) * high

    done = torch.rand(B, 1, generator=generator) < 0.2
    return TensorDict({
        "observation": rand(B, 3), "desired_goal": rand(B, 2), "action": ACTIONS[algorithm].rand((B,)),
        "next": {"observation": rand(B, 3), "desired_goal": rand(B, 2), "reward": -torch.ones(B, 1),
                 "done": done, "terminated": done.clone()},
    }, [B])


def time_it(step, iters: int, warmup: int) -> float:
    for _ in range(warmup):
        step()
    best = float("inf")
    for _ in range(3):  # best of 3 blocks: the machine is shared
        t = time.perf_counter()
        for _ in range(iters):
            step()
        best = min(best, (time.perf_counter() - t) / iters)
    return best * 1e3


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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--iters", type=int, default=200)
    parser.add_argument("--algorithms", nargs="+", default=["ddqn", "sac"])
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile setting (slow to build)")
    args = parser.parse_args(argv)
    settings = {
        "stock": dict(lean=False),
        "lean": dict(),
        "lean+novmap": dict(deactivate_vmap=True),
        "compile": dict(compile=True),
    }
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for algorithm in args.algorithms:
            gen = torch.Generator().manual_seed(0)
            batch = make_batch(algorithm, gen)
            for setting, kw in settings.items():
                if setting == "lean+novmap" and algorithm != "sac":
                    continue
                if setting == "compile" and args.no_compile:
                    continue
                torch.manual_seed(0)
                agent = make_agent(algorithm, OBS, GOAL, ACTIONS[algorithm], **kw)
                t0 = time.perf_counter()
                agent.update(batch.clone())
                agent.update(batch.clone())
                first = time.perf_counter() - t0
                ms = time_it(lambda: agent.update(batch), args.iters, warmup=10)
                rows.append((threads, algorithm, setting, ms, first))
                print(f"  threads={threads} {algorithm:5s} {setting:12s} {ms:7.3f} ms  (first two updates {first:.2f} s)",
                      file=sys.stderr, flush=True)
            torch.manual_seed(0)
            step = raw_update(algorithm, batch)
            rows.append((threads, algorithm, "raw", time_it(step, args.iters, warmup=10), 0.0))
    print(f"\none update, batch {B}, hidden 4x128, torch {torch.__version__}, {os.cpu_count()} CPUs visible")
    print(f"{'threads':>7} {'algo':>5} {'setting':>12} {'ms/update':>10} {'vs stock':>9}")
    stock = {(t, a): ms for t, a, s, ms, _ in rows if s == "stock"}
    for t, a, s, ms, _ in rows:
        print(f"{t:>7} {a:>5} {s:>12} {ms:>10.3f} {stock[(t, a)] / ms:>8.2f}x")


if __name__ == "__main__":
    main()
