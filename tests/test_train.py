"""The training program end to end: ``train.py`` run as a subprocess with tiny budgets.

Every algorithm (lrgp, ddqn, ddqn_her, sac, sac_her) and every agent choice of both levels
(agent.high = sac, td3, ddpg, ddqn; agent.low = ddqn on grids, sac on Pendulum) writes the files of
docs/design.md ("A training run writes"); a 2x2 multirun writes one run directory per job; a resumed run
gives the same evaluations as an uninterrupted one; and a bad config fails before any training,
with a non-zero exit code and a message naming the key. Whether a run *learns* is tested elsewhere.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from lrgp_torchrl.utils import describe_machine

REPO = Path(__file__).resolve().parents[1]

#: docs/design.md, "A training run writes": the columns of eval.csv, in this order
EVAL_COLUMNS = ["episode", "env_steps", "success_rate", "subgoals_mean", "subgoals_success_mean",
                "steps_success_mean", "max_proposals_rate", "low_success_rate", "high_buffer", "low_buffer",
                "reachable_size", "allowed_size", "wall_time_s"]
#: columns that do not apply to a flat baseline (empty there)
HIERARCHY_COLUMNS = ["subgoals_mean", "subgoals_success_mean", "max_proposals_rate", "low_success_rate",
                     "high_buffer", "reachable_size", "allowed_size"]
#: docs/design.md: summary.json holds the final evaluation's metrics under the same names, and these
SUMMARY_TOTALS = ["episodes", "env_steps", "wall_time_s", "episodes_per_s"]

#: tiny networks and buffers, no logger, no progress output
SMALL = ["agent.high.buffer_size=500", "agent.low.buffer_size=500", "agent.high.batch_size=16",
         "agent.low.batch_size=16", "agent.high.hidden=[16,16]", "agent.low.hidden=[16,16]", "logger=none",
         "train.progress=none"]
TINY = ["train.episodes=20", "eval.every=10", "eval.episodes=5", *SMALL]
GRID = ["env.size=5"]
PENDULUM = ["env=pendulum", "env.max_steps=50"]


#: put first on every command line here (later overrides win): one env at a time, so that evaluations
#: fall on exact episode counts, one torch thread (tests run side by side on 2 cores) and eager
#: updates (a compile costs seconds per process; tests/test_fused.py tests the compiled updates)
BASE = ["train.num_envs=1", "threads=1", "agent.low.compile=false", "agent.high.compile=false"]


def compose_config(*overrides: str):
    """The program's config for ``overrides``, composed in-process and validated as ``train.py``
    validates it (for the tests that drive the learners and the loop directly)."""
    from hydra import compose, initialize_config_dir

    from lrgp_torchrl.config import register_configs, validate_all

    register_configs()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=list(overrides))
    validate_all(cfg)
    return cfg


def run_train(*args: str, run_dir: Path | None = None, timeout: float = 150) -> subprocess.CompletedProcess:
    # a resume keeps the run's own settings (repeating them is allowed, changing them is not)
    base = [] if any(a.startswith("resume=") for a in args) else BASE
    flags = [a for a in args[:1] if a in ("-m", "--multirun")]  # Hydra's flag must come before the overrides
    cmd = [sys.executable, "train.py", *flags, *base, *args[len(flags):]]
    if run_dir is not None:
        cmd.append(f"hydra.run.dir={run_dir}")
    env = {**os.environ, "RL_LOGGING_LEVEL": "WARNING"}
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


def start_train(*args: str, run_dir: Path) -> subprocess.Popen:
    env = {**os.environ, "RL_LOGGING_LEVEL": "WARNING"}
    return subprocess.Popen([sys.executable, "train.py", *BASE, *args, f"hydra.run.dir={run_dir}"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait(proc: subprocess.Popen, timeout: float = 150) -> subprocess.CompletedProcess:
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def assert_ok(res: subprocess.CompletedProcess):
    assert res.returncode == 0, f"train.py failed ({res.returncode}):\n{res.stderr[-4000:]}"


def read_eval(run_dir: Path) -> tuple[list[str], list[dict]]:
    with open(run_dir / "eval.csv", newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames), list(reader)


def check_run_files(run_dir: Path, *, episodes: int, every: int, algorithm: str, high: str | None = None,
                    low: str | None = None):
    """eval.csv, summary.json, checkpoints/last.pt and config.yaml of a finished run."""
    header, rows = read_eval(run_dir)
    assert header == EVAL_COLUMNS
    expected = list(range(every, episodes + 1, every))
    if not expected or expected[-1] != episodes:
        expected.append(episodes)
    assert [int(r["episode"]) for r in rows] == expected
    steps = [int(r["env_steps"]) for r in rows]
    assert steps == sorted(steps) and steps[0] > 0
    hierarchical = algorithm == "lrgp"
    for r in rows:
        assert 0.0 <= float(r["success_rate"]) <= 1.0
        assert float(r["wall_time_s"]) > 0
        assert int(r["low_buffer"]) > 0
        for c in HIERARCHY_COLUMNS:
            if not hierarchical:
                assert r[c] == "", f"flat baseline {algorithm}: column {c} should be empty, got {r[c]!r}"
        if hierarchical:
            for c in ("subgoals_mean", "max_proposals_rate", "high_buffer", "reachable_size"):
                assert r[c] != "", f"lrgp: column {c} is empty"
            assert int(r["high_buffer"]) > 0 and int(r["reachable_size"]) > 0

    summary = json.loads((run_dir / "summary.json").read_text())
    metric_names = [c for c in EVAL_COLUMNS if c not in ("episode", "env_steps", "wall_time_s")]
    missing = set(metric_names + SUMMARY_TOTALS) - set(summary)
    assert not missing, f"summary.json lacks {sorted(missing)}"
    last = rows[-1]
    assert summary["episodes"] == episodes
    assert summary["env_steps"] == int(last["env_steps"])
    assert summary["success_rate"] == pytest.approx(float(last["success_rate"]), abs=1e-5)
    assert summary["low_buffer"] == int(last["low_buffer"])
    assert summary["wall_time_s"] >= float(last["wall_time_s"]) * 0.999
    assert summary["episodes_per_s"] == pytest.approx(episodes / summary["wall_time_s"], rel=1e-6)
    if not hierarchical:
        assert all(summary[c] is None for c in HIERARCHY_COLUMNS)

    log = (run_dir / "train.log").read_text().splitlines()
    assert "started" in log[0] and f"episode {episodes}/{episodes}" in log[-2] and "done: " in log[-1]
    assert describe_machine() in log[0]  # the machine its wall times belong to

    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
    assert ckpt["episode"] == episodes
    assert {"learner", "rng", "curve", "config"} <= set(ckpt)

    cfg = OmegaConf.load(run_dir / "config.yaml")
    assert cfg.algorithm == algorithm
    assert cfg.train.episodes == episodes
    if high is not None:
        assert cfg.agent.high.algorithm == high
    if low is not None:
        assert cfg.agent.low.algorithm == low
    return rows, summary


# --- every algorithm and every agent choice ---------------------------------------------------
RUNS = {
    # id: (overrides, algorithm, agent.high, agent.low)
    "lrgp": (["algo=lrgp", *GRID], "lrgp", "sac", "ddqn"),
    "ddqn": (["algo=ddqn", *GRID], "ddqn", None, "ddqn"),
    "ddqn_her": (["algo=ddqn_her", *GRID, "train.num_envs=2"], "ddqn_her", None, "ddqn"),
    "sac": (["algo=sac", *PENDULUM], "sac", None, "sac"),
    "sac_her": (["algo=sac_her", *PENDULUM], "sac_her", None, "sac"),
    "high_td3": (["agent.high=td3", *GRID], "lrgp", "td3", "ddqn"),
    "high_ddpg": (["agent.high=ddpg", *GRID], "lrgp", "ddpg", "ddqn"),
    "high_ddqn": (["agent.high=ddqn", *GRID, "train.num_envs=2"], "lrgp", "ddqn", "ddqn"),
    # Pendulum: SAC at both levels (env/pendulum.yaml selects agent.low=sac)
    "low_sac_pendulum": ([*PENDULUM], "lrgp", "sac", "sac"),
}


@pytest.mark.parametrize("name", list(RUNS))
def test_run_writes_files(tmp_path, name):
    overrides, algorithm, high, low = RUNS[name]
    run_dir = tmp_path / "run"
    # the csv logger on: every algorithm's losses get logged (TD3 also returns per-sample values)
    res = run_train(*overrides, *TINY, "logger=csv", "train.log_every=5", run_dir=run_dir)
    assert_ok(res)
    check_run_files(run_dir, episodes=20, every=10, algorithm=algorithm, high=high, low=low)
    (train_logs,) = (run_dir / "logs").glob("*/scalars/train")
    assert (train_logs / "success_rate.csv").is_file() and any(train_logs.rglob("loss*.csv"))


def test_readme_command(tmp_path):
    """``python train.py env=minigrid_empty agent.high=sac`` exactly as written (15x15), with only
    budget overrides appended."""
    run_dir = tmp_path / "run"
    res = run_train("env=minigrid_empty", "agent.high=sac", "train.episodes=10", "eval.every=5",
                    "eval.episodes=5", *SMALL, run_dir=run_dir)
    assert_ok(res)
    check_run_files(run_dir, episodes=10, every=5, algorithm="lrgp", high="sac", low="ddqn")
    assert OmegaConf.load(run_dir / "config.yaml").env.size == 15
    assert "done: 10 episodes" in res.stdout


def test_multirun_2x2(tmp_path):
    sweep = tmp_path / "sweep"
    res = run_train("-m", "seed=0,1", "agent.high=sac,td3", *GRID, "train.episodes=10", "eval.every=5",
                    "eval.episodes=5", *SMALL, f"hydra.sweep.dir={sweep}")
    assert_ok(res)
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert len(jobs) == 4, [p.name for p in jobs]
    seen = set()
    for job in jobs:
        cfg = OmegaConf.load(job / "config.yaml")
        seen.add((cfg.seed, cfg.agent.high.algorithm))
        check_run_files(job, episodes=10, every=5, algorithm="lrgp", high=cfg.agent.high.algorithm, low="ddqn")
        assert len(job.name) < 255
    assert seen == {(0, "sac"), (0, "td3"), (1, "sac"), (1, "td3")}


# --- resume -----------------------------------------------------------------------------------
def _rows_but_wall_time(run_dir: Path) -> list[dict]:
    _, rows = read_eval(run_dir)
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def _check_resume(tmp_path, overrides, half: int, full: int, every: int, repeat: bool = False):
    """A ``full``-episode run, and a ``half``-episode run resumed to ``full``: identical eval.csv
    rows (all columns but wall_time_s) and final summaries. ``repeat``: the resume command repeats
    the original command's overrides (as a user re-running it with ``resume=`` added would)."""
    a, b = tmp_path / "uninterrupted", tmp_path / "resumed"
    pa = start_train(*overrides, f"train.episodes={full}", run_dir=a)
    pb = start_train(*overrides, f"train.episodes={half}", run_dir=b)
    ra, rb = wait(pa), wait(pb)
    assert_ok(ra)
    assert_ok(rb)
    assert [int(r["episode"]) for r in read_eval(b)[1]][-1] >= half
    # the resumed invocation's own Hydra output dir is kept out of the repository
    res = run_train(*(overrides if repeat else ()), f"resume={b}", f"train.episodes={full}",
                    run_dir=tmp_path / "resume_invocation")
    assert_ok(res)
    rows_a, rows_b = _rows_but_wall_time(a), _rows_but_wall_time(b)
    assert [int(r["episode"]) for r in rows_b] == [int(r["episode"]) for r in rows_a]
    assert rows_b == rows_a
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    timing = ("wall_time_s", "episodes_per_s")
    assert {k: v for k, v in sb.items() if k not in timing} == {k: v for k, v in sa.items() if k not in timing}
    assert OmegaConf.load(b / "config.yaml").train.episodes == full
    assert torch.load(b / "checkpoints" / "last.pt", weights_only=False)["episode"] == sa["episodes"]
    return rows_a


def test_resume_gives_identical_evaluations(tmp_path):
    """LRGP on a 5x5 grid: 200 episodes in one go == 100 episodes, then resume=<run dir>
    train.episodes=200 (RNGs, replay buffers, env and eval env state, goal stacks and HER's pending
    episodes all come from the checkpoint)."""
    overrides = [*GRID, "eval.every=50", "eval.episodes=10", "agent.high.buffer_size=2000",
                 "agent.low.buffer_size=2000", "agent.high.batch_size=32", "agent.low.batch_size=32",
                 "agent.high.hidden=[32,32]", "agent.low.hidden=[32,32]", "agent.high.updates_per_episode=1",
                 "agent.low.updates_per_episode=1", "logger=none", "train.progress=none"]
    rows = _check_resume(tmp_path, overrides, half=100, full=200, every=50, repeat=True)
    assert [int(r["episode"]) for r in rows] == [50, 100, 150, 200]
    # the low buffer wrapped around before the checkpoint: its write cursor was restored too
    assert int(rows[1]["low_buffer"]) == 2000


def test_resume_flat_baseline_mid_episode(tmp_path):
    """DDQN+HER on the stock Collector with 4 parallel envs: the checkpoint falls while 3 episodes
    are in progress (the collector's carrier, the envs' state and HER's pending steps resume)."""
    overrides = ["algo=ddqn_her", *GRID, "train.num_envs=4", "eval.every=25", "eval.episodes=5", *SMALL]
    _check_resume(tmp_path, overrides, half=50, full=100, every=25)
    # resuming a run that already finished evaluates nothing more: eval.csv and summary unchanged
    b = tmp_path / "resumed"
    rows, summary = _rows_but_wall_time(b), json.loads((b / "summary.json").read_text())
    assert_ok(run_train(f"resume={b}", "train.episodes=100", run_dir=tmp_path / "resume_again"))
    assert _rows_but_wall_time(b) == rows
    timing = ("wall_time_s", "episodes_per_s")
    again = json.loads((b / "summary.json").read_text())
    assert {k: v for k, v in again.items() if k not in timing} == {k: v for k, v in summary.items() if k not in timing}
    # fewer episodes than the run has done: an error naming the key, nothing written
    res = run_train(f"resume={b}", "train.episodes=50", run_dir=tmp_path / "resume_fewer")
    assert res.returncode == 2 and "train.episodes" in res.stderr
    assert not (tmp_path / "resume_fewer").exists()  # the invocation's own Hydra folder is removed
    assert _rows_but_wall_time(b) == rows


def test_a_ddqn_high_agent_follows_the_epsilon_schedule():
    """Table A.3's epsilon-greedy schedule (Figure A.1) drives every DDQN: the low agent's and a
    DDQN high agent's exploration, and the collector's epsilon-greedy answers, alike."""
    from lrgp_torchrl.training.learners import LRGPLearner

    cfg = compose_config("agent.high=ddqn", *GRID, *SMALL)
    learner = LRGPLearner(cfg, 0)
    for episode in (0, 2000, 20000):
        eps = learner.set_episode(episode)
        assert learner.low.epsilon == pytest.approx(eps)
        assert learner.high.epsilon == pytest.approx(eps)
        assert learner.collector.epsilon == pytest.approx(eps)
    assert eps == pytest.approx(cfg.exploration.end, abs=1e-4)


def test_next_run_subgoals_reach_the_high_buffers_expansion():
    """``env.next_run_subgoals`` (via ``lrgp.next_run_subgoals``) sets the expansion of the high
    buffer the collector writes through; off by default."""
    from lrgp_torchrl.data import HighLevelTransitionsTransform
    from lrgp_torchrl.training.learners import LRGPLearner

    for extra, expected in (([], False), (["env.next_run_subgoals=true"], True)):
        cfg = compose_config(*GRID, *SMALL, *extra)
        assert cfg.lrgp.next_run_subgoals is expected
        learner = LRGPLearner(cfg, 0)
        (expansion,) = [t for t in learner.high_buffer.transform if isinstance(t, HighLevelTransitionsTransform)]
        assert expansion.next_run_subgoals is expected


def test_each_levels_updates_draw_their_replay_batches_at_once_the_same_batches():
    """Each replay buffer samples from a generator of its own, seeded from the run's seed and saved
    in checkpoints, so ``LRGPLearner.update`` draws a level's batches for all its updates at once
    (``lrgp_torchrl.data.sample_batches``) and trains exactly as sampling before each update
    would: the same parameters afterwards, the SAC high level's random actions included."""
    from lrgp_torchrl.data import has_own_generator
    from lrgp_torchrl.training.learners import LRGPLearner

    cfg = compose_config(*GRID, *SMALL, "train.num_envs=4", "agent.low.compile=false", "agent.high.compile=false")
    a = LRGPLearner(cfg, 0)
    assert has_own_generator(a.low_buffer) and has_own_generator(a.high_buffer)
    a.set_episode(0)
    episodes = a.episodes()
    while len(a.low_buffer) < 16 or len(a.high_buffer) < 16:
        next(episodes)
    state = a.state_dict()
    assert state["low_buffer"]["_rng"] is not None and state["high_buffer"]["_rng"] is not None
    b = LRGPLearner(cfg, 0)
    b.load_state_dict(state)
    torch.manual_seed(0)
    a.update(3)  # 3 episodes: 3 x 5 batches per level, each level's drawn at once
    torch.manual_seed(0)
    for agent, buffer, n in ((b.low, b.low_buffer, 3 * b.low_updates), (b.high, b.high_buffer, 3 * b.high_updates)):
        for _ in range(n):
            agent.update(buffer.sample())
    for x, y in ((a.low, b.low), (a.high, b.high)):
        assert x.update_count == y.update_count == 15
        for (name, p), q in zip(x.loss_module.named_parameters(), y.loss_module.parameters()):
            assert torch.equal(p, q), name
    # and each buffer's generator is where the one-by-one draws left it
    for x, y in ((a.low_buffer, b.low_buffer), (a.high_buffer, b.high_buffer)):
        assert torch.equal(x._rng.get_state(), y._rng.get_state())


def test_an_lrgp_checkpoint_from_before_her_moved_to_the_low_buffer_loads():
    """Checkpoints written before HER's pending episodes became the low buffer's state (its
    HERTransform) held them in the collector's "her" entry, with a buffer state without transform
    state: such a checkpoint still loads, and HER continues from its pending episodes."""
    import copy

    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from lrgp_torchrl.training.learners import LRGPLearner

    cfg = compose_config(*GRID, *SMALL, "train.num_envs=2", "agent.low.compile=false", "agent.high.compile=false")
    a = LRGPLearner(cfg, 0)
    a.set_episode(0)  # epsilon 1: the empty reachability table answers "reachable" at random
    a.collector._init_state()
    for _ in range(3):
        a.collector._tick()
    assert int(a.her.lengths.sum()) > 0  # steps are pending
    new = a.state_dict()
    assert "her" not in new["collector"]
    old = copy.deepcopy(new)
    old["collector"]["her"] = a.her.state_dict()
    old["low_buffer"]["_transforms"] = ReplayBuffer(storage=LazyTensorStorage(1)).state_dict()["_transforms"]
    for state in (new, old):
        b = LRGPLearner(cfg, 0)
        b.load_state_dict(state)
        assert b.her.lengths.tolist() == a.her.lengths.tolist()
        assert torch.equal(b.her._episodes, a.her._episodes)
        assert torch.equal(b.her.generator.get_state(), a.her.generator.get_state())


# --- bad configs fail fast --------------------------------------------------------------------
#: what needs the program itself (Hydra's schema errors, the message path, the run dir clean-up);
#: every key's bad value is checked in-process in tests/test_config.py
BAD = {
    "ddqn_on_pendulum": (["env=pendulum", "agent.low=ddqn"], "agent.low"),
    "wrong_key": (["foo=1"], "foo"),
    "wrong_nested_key": (["train.foo=1"], "train.foo"),
    "wrong_type": (["train.episodes=abc"], "train.episodes"),
    "unknown_env": (["env.name=nope"], "env.name"),
    "algorithm_without_algo_group": (["algorithm=ddqn"], "algo=ddqn"),
    "her_enabled_is_the_algorithms": (["her.enabled=false"], "her.enabled"),
    **({} if torch.cuda.is_available() else {"cuda_without_cuda": (["device=cuda"], "device")}),
    **({} if __import__("importlib").util.find_spec("wandb") else {"wandb_not_installed": (["logger=wandb"], "logger.backend")}),
    **({} if __import__("importlib").util.find_spec("gymnasium_robotics")
       else {"pointmaze_not_installed": (["env=pointmaze"], "gymnasium-robotics")}),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_config_fails_before_training(tmp_path, name):
    overrides, key = BAD[name]
    run_dir = tmp_path / "run"
    logger = [] if any(o.startswith("logger") for o in overrides) else ["logger=none"]
    res = run_train(*overrides, "train.episodes=5", "eval.episodes=5", *logger, "train.progress=none",
                    run_dir=run_dir, timeout=60)
    assert res.returncode != 0
    assert key in res.stderr, res.stderr
    assert "Traceback" not in res.stderr, "a bad config should give a message, not a stack trace"
    for written in ("eval.csv", "summary.json", "checkpoints", "config.yaml"):
        assert not (run_dir / written).exists(), f"{written} was written: training started"
    # Hydra's directory for the failed run is removed when it holds only Hydra's own files
    assert not run_dir.exists() or {c.name for c in run_dir.iterdir()} - {".hydra", "train.log"}


def test_a_failed_config_check_leaves_no_empty_folders_under_outputs(tmp_path):
    """The run dir Hydra made (``outputs/<env>/<algo>/<date>``) goes, with the folders above it
    that it leaves empty; ``outputs/`` itself, folders holding other runs, and anything outside the
    working directory stay."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_script", REPO / "train.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run = tmp_path / "outputs" / "pendulum" / "lrgp" / "2026-12-22_03-41-00_seed0"
    (run / ".hydra").mkdir(parents=True)
    (run / "train.log").write_text("")
    other = tmp_path / "outputs" / "minigrid_empty" / "lrgp" / "an_earlier_run"
    other.mkdir(parents=True)
    mod._discard_unused_run_dir(str(run), root=str(tmp_path))
    assert not (tmp_path / "outputs" / "pendulum").exists()
    assert other.is_dir() and (tmp_path / "outputs").is_dir()
    # a second failed run beside an earlier one of the same algo: only its own folder goes
    run2 = other.parent / "2026-12-22_03-42-00_seed0"
    (run2 / ".hydra").mkdir(parents=True)
    mod._discard_unused_run_dir(str(run2), root=str(tmp_path))
    assert not run2.exists() and other.is_dir()
    # a run that wrote something is kept; a run dir outside root: only itself goes
    (run2 / "checkpoints").mkdir(parents=True)
    mod._discard_unused_run_dir(str(run2), root=str(tmp_path))
    assert run2.is_dir()
    outside = tmp_path / "elsewhere" / "deep" / "run"
    outside.mkdir(parents=True)
    mod._discard_unused_run_dir(str(outside), root=str(tmp_path / "outputs"))
    assert not outside.exists() and (tmp_path / "elsewhere" / "deep").is_dir()


def test_resume_rejects_a_missing_run_dir(tmp_path):
    res = run_train(f"resume={tmp_path / 'nope'}", run_dir=tmp_path / "run", timeout=60)
    assert res.returncode != 0
    assert "resume" in res.stderr


def test_resume_keeps_hydra_files_inside_the_resumed_run(tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_script", REPO / "train.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run = tmp_path / "a"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(b"")
    argv = mod._resume_run_dir([f"resume={run}", "train.episodes=9"])
    assert argv[-1].startswith(f"hydra.run.dir={run}/resumes/")
    assert mod._resume_run_dir([f"resume={run}", "hydra.run.dir=x"]) == [f"resume={run}", "hydra.run.dir=x"]
    assert mod._resume_run_dir(["seed=1"]) == ["seed=1"]
    # a path that is not a run fails before Hydra would create <path>/resumes/...
    with pytest.raises(SystemExit):
        mod._resume_run_dir([f"resume={tmp_path / 'nope'}"])
    assert "not a run directory" in capsys.readouterr().err
    assert not (tmp_path / "nope").exists()


def test_resume_rejects_overrides_of_what_the_run_was_trained_with(tmp_path):
    """A resume may extend a run (train.episodes, eval.every, ...), not change what its checkpoint
    holds (seed, sizes, networks): those fail before anything is loaded, naming the key."""
    from lrgp_torchrl.config import ConfigError, resolve_resume

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(b"")
    (run / "config.yaml").write_text("algorithm: lrgp\nseed: 0\n")
    cfg = OmegaConf.create({"resume": str(run)})
    merged, run_dir = resolve_resume(cfg, "ignored", ["train.episodes=99", "eval.every=10", "threads=2"])
    assert merged.train.episodes == 99 and merged.eval.every == 10 and run_dir == str(run)
    # evaluation-only rules change no training state: a resume may evaluate under another one
    merged, _ = resolve_resume(cfg, "ignored", ["lrgp.test_retry=direct", "lrgp.retry_noise=policy"])
    assert merged.lrgp.test_retry == "direct" and merged.lrgp.retry_noise == "policy"
    for override in ("seed=3", "env.size=9", "eval.episodes=20", "train.num_envs=2", "agent.low.hidden=[64]",
                     "algo=sac"):
        with pytest.raises(ConfigError, match=override.split("=")[0].replace(".", r"\.")):
            resolve_resume(cfg, "ignored", [override])
    # the original command repeated (values equal to the saved ones, groups included) is accepted
    merged, _ = resolve_resume(cfg, "ignored", ["seed=0", "algo=lrgp", "train.episodes=99"])
    assert merged.seed == 0 and merged.train.episodes == 99
    # a group choice is compared with the one Hydra recorded for the run, where there is a record
    # (a group file's name need not be the value it sets: env=pendulum_thesis sets env.name=pendulum)
    (run / ".hydra").mkdir()
    (run / ".hydra" / "hydra.yaml").write_text("hydra:\n  runtime:\n    choices:\n      env: pendulum_thesis\n")
    (run / "config.yaml").write_text("algorithm: lrgp\nseed: 0\nenv:\n  name: pendulum\n")
    merged, _ = resolve_resume(cfg, "ignored", ["env=pendulum_thesis", "train.episodes=99"])
    assert merged.env.name == "pendulum"
    with pytest.raises(ConfigError, match="env"):
        resolve_resume(cfg, "ignored", ["env=pendulum"])


# --- checkpoints by time -------------------------------------------------------------------------
@pytest.mark.parametrize("minutes,expect_periodic", [(1e-7, True), (0.0, False)])
def test_checkpoints_are_written_by_time(tmp_path, monkeypatch, minutes, expect_periodic):
    """``train.checkpoint_minutes``: a checkpoint whenever that much time passed since the last one
    (here: after every collected batch), whatever ``train.checkpoint_every`` says (0: off); with 0
    minutes only the final checkpoint is written."""
    from lrgp_torchrl.training import loop

    saved = []
    real = loop.save_atomic
    monkeypatch.setattr(loop, "save_atomic", lambda obj, path: (saved.append(obj["episode"]), real(obj, path)))
    cfg = compose_config(*GRID, "train.episodes=12", "train.num_envs=4", "eval.every=0", "eval.episodes=2",
                         "train.checkpoint_every=0", f"train.checkpoint_minutes={minutes}", *SMALL)
    loop.train(cfg, tmp_path)
    assert (tmp_path / "checkpoints" / "last.pt").is_file()
    if expect_periodic:
        assert len(saved) >= 3 and saved == sorted(saved) and saved[0] < 12, saved
    else:
        assert saved == [12]


def test_the_program_exits_after_its_exit_handlers_and_threads_without_teardown(tmp_path):
    """``train.py`` ends with ``_exit_without_teardown``: exit handlers run and non-daemon threads
    finish (as at a normal exit), worker pools whose shutdown is a threading exit hook included
    (a ``concurrent.futures`` pool, as a launcher or the compiler may leave), buffered output is
    flushed, the exit status is 0."""
    marker = tmp_path / "thread_done"
    code = "\n".join([
        "import atexit, sys, threading, time",
        "from concurrent.futures import ThreadPoolExecutor",
        "import train",
        "atexit.register(lambda: print('exit handler ran'))",
        f"threading.Thread(target=lambda: (time.sleep(0.3), open({str(marker)!r}, 'w').close())).start()",
        "pool = ThreadPoolExecutor(2); pool.submit(time.sleep, 0.1)  # kept, never shut down",
        "sys.stdout.write('buffered, no newline')",
        "train._exit_without_teardown()",
        "print('not reached')",
    ])
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=30)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.startswith("buffered, no newline") and "exit handler ran" in res.stdout
    assert "not reached" not in res.stdout
    assert marker.exists()


def test_a_crash_in_training_closes_the_logger_and_propagates(tmp_path, monkeypatch):
    # tensorboard's writer holds up to two minutes of scalars in memory: a run that dies must flush them
    from lrgp_torchrl.training import loop

    class Recorder:
        def __init__(self):
            self.scalars, self.closed = [], 0

        def log_scalar(self, name, value, step=None):
            self.scalars.append((name, step))

        def close(self):
            self.closed += 1

    recorder = Recorder()
    monkeypatch.setattr(loop, "make_logger", lambda *args, **kwargs: recorder)
    calls = {"n": 0}
    update = loop.LRGPLearner.update

    def failing_update(self, n):
        calls["n"] += 1
        if calls["n"] == 15:
            raise RuntimeError("boom")
        return update(self, n)

    monkeypatch.setattr(loop.LRGPLearner, "update", failing_update)
    cfg = compose_config(*BASE, *GRID, *TINY, "logger=csv")
    with pytest.raises(RuntimeError, match="boom"):
        loop.train(cfg, tmp_path)
    assert recorder.closed == 1
    assert ("eval/success_rate", 10) in recorder.scalars  # what was logged before the crash


def test_fewer_episodes_than_parallel_ones_says_so(tmp_path):
    out = run_train(*GRID, *SMALL, "train.episodes=3", "train.num_envs=4", "eval.every=0", "eval.episodes=2",
                    run_dir=tmp_path)
    assert out.returncode == 0, out.stderr
    log = (tmp_path / "train.log").read_text()
    assert "note: 3 episode(s) to go with 4 in parallel (train.num_envs)" in log
    assert "train.num_envs=3 runs exactly as many" in log
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 3 <= summary["episodes"] <= 6
    # a budget of at least B episodes says nothing
    out = run_train(*GRID, *SMALL, "train.episodes=4", "train.num_envs=4", "eval.every=0", "eval.episodes=2",
                    run_dir=tmp_path / "b")
    assert out.returncode == 0, out.stderr
    assert "note:" not in (tmp_path / "b" / "train.log").read_text()
