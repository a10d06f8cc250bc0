"""Behaviour unchanged by refactors: a fixed-seed LRGP run and a fixed-seed flat DDQN+HER run
write the ``eval.csv`` that the same commands wrote at commit 00f6de8 (before the 2026-12-17
changes: torch-free config validation, the choices module, fused learned alpha, test-time rules,
time-based checkpoints), every column but ``wall_time_s``; recorded again on 2026-12-22, when the
replay buffers got generators of their own (``tests/data/regression/README.md``).

Floating-point results depend on the CPU's kernels (docs/speed.md, "Two CPU models": one seed is
not the same run on two CPU models), so the comparison runs only on the CPU model the files were
recorded on (``tests/data/regression/cpu.txt``) and is skipped elsewhere, saying so.
"""
import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lrgp_torchrl.utils import cpu_model

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "regression"
SMALL = ["agent.high.buffer_size=2000", "agent.low.buffer_size=2000", "agent.high.batch_size=32",
         "agent.low.batch_size=32", "agent.high.hidden=[32,32]", "agent.low.hidden=[32,32]", "logger=none",
         "train.progress=none", "threads=1", "seed=0", "eval.every=50", "eval.episodes=10",
         "agent.low.compile=false", "agent.high.compile=false"]
#: name -> overrides (the defaults of 00f6de8 spelled out: one env at a time for LRGP, one thread)
RUNS = {
    "lrgp_empty5": ["env.size=5", "train.episodes=100", "train.num_envs=1", *SMALL],
    "ddqnher_empty5": ["algo=ddqn_her", "env.size=5", "train.episodes=100", "train.num_envs=4", *SMALL],
}


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(f)]


@pytest.mark.parametrize("name", list(RUNS))
def test_fixed_seed_runs_write_the_recorded_eval_csv(tmp_path, name):
    recorded_cpu = (DATA / "cpu.txt").read_text().strip()
    if cpu_model() != recorded_cpu:
        pytest.skip(f"recorded on {recorded_cpu!r}; this CPU is {cpu_model()!r} (other kernels, other floats)")
    env = {**os.environ, "RL_LOGGING_LEVEL": "WARNING"}
    res = subprocess.run([sys.executable, "train.py", *RUNS[name], f"hydra.run.dir={tmp_path / 'run'}"], cwd=REPO,
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    got, expected = _rows(tmp_path / "run" / "eval.csv"), _rows(DATA / f"{name}.csv")
    assert [r["episode"] for r in got] == [r["episode"] for r in expected]
    assert got == expected
