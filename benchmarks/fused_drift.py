"""How far the fused updates drift from the stock TorchRL losses along a training trajectory.

A fused and a stock agent (thesis networks, 4 x 128, batch 256) take the same ``--updates`` updates
on the same random batches and random draws; prints the relative distance of their parameters
(``|p_fused - p_stock| / |p_stock|``) for DDQN and SAC. ``--fused-module PATH`` swaps in another
version of ``lrgp_torchrl/modules/fused.py`` (e.g. an earlier one from ``git show``).

    python benchmarks/fused_drift.py --updates 300
    git show 7e780c7:lrgp_torchrl/modules/fused.py > /tmp/fused_autograd.py
    python benchmarks/fused_drift.py --updates 300 --fused-module /tmp/fused_autograd.py
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import sys

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)
import update_speed  # noqa: E402  (its specs and batches)
from lrgp_torchrl.modules import make_agent  # noqa: E402


def _load_fused(path: str):
    source = open(path).read().replace("from .networks import", "from lrgp_torchrl.modules.networks import")
    spec = importlib.util.spec_from_loader("fused_alt", loader=None)
    module = importlib.util.module_from_spec(spec)
    exec(compile(source, path, "exec"), module.__dict__)
    return module


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--updates", type=int, default=300)
    p.add_argument("--fused-module", default=None, help="path of another fused.py to compare instead")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    alt = _load_fused(args.fused_module) if args.fused_module else None
    for algo in ("ddqn", "sac"):
        agents = []
        for fused in (True, False):
            torch.manual_seed(0)
            agents.append(make_agent(algo, update_speed.OBS, update_speed.GOAL, update_speed.ACTIONS[algo], fused=fused))
        if alt is not None:
            agents[0]._fused = alt.fused_update(agents[0].loss_module)
            agents[0]._loss_backward = agents[0]._fused
        for step in range(args.updates):
            batch = update_speed.make_batch(algo, torch.Generator().manual_seed(step))
            for agent in agents:
                torch.manual_seed(1000 + step)
                agent.update(batch.clone())
        fused, stock = (torch.cat([q.detach().flatten() for q in a.loss_module.parameters()]) for a in agents)
        print(f"{algo}: relative parameter distance after {args.updates} updates: "
              f"{float((fused - stock).norm() / stock.norm()):.3g}")


if __name__ == "__main__":
    main()
