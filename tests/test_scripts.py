"""The programs around train.py: evaluate.py, scripts/aggregate.py and the Hydra sweep presets
(docs/sweeps.md), on tiny real training runs."""
from __future__ import annotations

import contextlib
import csv
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TINY = ["train.num_envs=1", "threads=1", "agent.low.compile=false", "agent.high.compile=false", "env.size=5", "train.episodes=20", "eval.every=10", "eval.episodes=5", "logger=none", "train.progress=none"]
LRGP_METRICS = {"success_rate", "subgoals_mean", "subgoals_success_mean", "steps_success_mean",
                "max_proposals_rate", "low_success_rate"}
FLAT_METRICS = {"success_rate", "steps_success_mean"}


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # its parent package is missing
        return False


needs_joblib = pytest.mark.skipif(not _installed("hydra_plugins.hydra_joblib_launcher"),
                                  reason="hydra-joblib-launcher is not installed (pip install -e '.[sweeps]')")


def _module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


evaluate = _module("lrgp_evaluate_script", ROOT / "evaluate.py")
aggregate = _module("lrgp_aggregate_script", ROOT / "scripts" / "aggregate.py")


def _env():
    return {**os.environ, "RL_LOGGING_LEVEL": "WARNING", "PYTHONPATH": str(ROOT)}


def _check(proc: subprocess.Popen | subprocess.CompletedProcess, what: str):
    out, err = (proc.stdout, proc.stderr) if isinstance(proc, subprocess.CompletedProcess) else proc.communicate(timeout=180)
    assert proc.returncode == 0, f"{what} failed ({proc.returncode}):\n{out}\n{err}"
    return out


def _train(run_dir: Path, *overrides: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "train.py", *TINY, *overrides, f"hydra.run.dir={run_dir}"], cwd=ROOT,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


#: the tests that read the `runs` fixture, kept on one pytest-xdist worker (the README runs the suite with
#: `-n auto --dist loadgroup`), so that its three training runs are made once
RUNS_GROUP = pytest.mark.xdist_group("trained_runs")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three tiny training runs, trained at the same time: LRGP seeds 0 and 1, DDQN+HER seed 0."""
    base = tmp_path_factory.mktemp("runs")
    dirs = {"lrgp0": base / "lrgp0", "lrgp1": base / "lrgp1", "flat": base / "flat"}
    procs = {"lrgp0": _train(dirs["lrgp0"], "seed=0"), "lrgp1": _train(dirs["lrgp1"], "seed=1"),
             "flat": _train(dirs["flat"], "algo=ddqn_her", "seed=0")}
    for name, p in procs.items():
        _check(p, f"train.py ({name})")
    for d in dirs.values():
        assert (d / "eval.csv").is_file() and (d / "checkpoints" / "last.pt").is_file()
    return dirs


def _eval_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "eval.csv") as f:
        return list(csv.DictReader(f))


# --- evaluate.py ----------------------------------------------------------------------------------
@RUNS_GROUP
def test_evaluate_cli_prints_metrics_writes_json_and_gif(runs, tmp_path):
    out_json, gif = tmp_path / "m.json", tmp_path / "ep.gif"
    proc = subprocess.run([sys.executable, "evaluate.py", str(runs["lrgp0"]), "--episodes", "6", "--json",
                           str(out_json), "--gif", str(gif)], cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=180)
    out = _check(proc, "evaluate.py")
    table = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in LRGP_METRICS:
            table[parts[0]] = parts[1]
    assert set(table) == LRGP_METRICS
    data = json.loads(out_json.read_text())
    assert LRGP_METRICS <= set(data)
    assert data["test_episodes"] == 6 and data["checkpoint_episode"] == 20
    assert data["seed"] == 0 + 10000  # seed + eval.seed_offset by default
    assert data["algorithm"] == "lrgp" and data["env"] == "minigrid_empty"
    for k in LRGP_METRICS:  # the JSON holds the printed numbers
        assert table[k] == evaluate._fmt(data[k] if data[k] is not None else float("nan"))
    assert 0.0 <= data["success_rate"] <= 1.0 and data["success_rate"] * 6 == pytest.approx(round(data["success_rate"] * 6))
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames > 1
        assert im.size == ((5 + 2) * 16, (5 + 2) * 16)


@RUNS_GROUP
def test_evaluate_is_deterministic_and_recording_changes_nothing(runs):
    m1, frames1, info = evaluate.evaluate_run(runs["lrgp0"], episodes=4, seed=3)
    m2, frames2, _ = evaluate.evaluate_run(runs["lrgp0"], episodes=4, seed=3, record=True)
    assert info["seed"] == 3 and info["test_episodes"] == 4
    assert frames1 == [] and len(frames2) >= 2
    assert set(m1) == LRGP_METRICS
    assert json.dumps(m1, sort_keys=True) == json.dumps(m2, sort_keys=True)  # NaN-safe equality
    assert all(f.dtype == np.uint8 and f.shape == frames2[0].shape for f in frames2)


@RUNS_GROUP
def test_evaluate_test_retry_override(runs, capsys):
    learner, cfg, _ = evaluate.load_learner(runs["lrgp0"], episodes=2, test_retry="penalised")
    assert cfg.lrgp.test_retry == "penalised" and learner.eval_collector.test_retry == "penalised"
    learner, cfg, _ = evaluate.load_learner(runs["lrgp0"], episodes=2)
    assert learner.eval_collector.test_retry == cfg.lrgp.test_retry == "not_allowed"  # the run's own
    assert evaluate.main([str(runs["flat"]), "--test-retry", "penalised"]) == 2
    assert "LRGP runs only" in capsys.readouterr().err
    assert evaluate.main([str(runs["lrgp0"]), "--test-retry", "always"]) == 2
    err = capsys.readouterr().err
    assert "--test-retry always" in err and "not_allowed" in err and "config.yaml" not in err  # the option's fault


@RUNS_GROUP
def test_evaluate_flat_run(runs):
    metrics, frames, info = evaluate.evaluate_run(runs["flat"], episodes=4, record=True)
    assert info["algorithm"] == "ddqn_her"
    assert set(metrics) == FLAT_METRICS
    # reset frame + one per step of episode 0, which ends by the 8 * 5 step time limit
    assert 2 <= len(frames) <= 8 * 5 + 1
    m_plain, _, _ = evaluate.evaluate_run(runs["flat"], episodes=4)
    assert json.dumps(m_plain, sort_keys=True) == json.dumps(metrics, sort_keys=True)


@RUNS_GROUP
def test_evaluate_stochastic_flag(runs, capsys):
    from lrgp_torchrl.training.loop import evaluate_flat

    learner, _, _ = evaluate.load_learner(runs["flat"], episodes=3)
    seen = []

    class Recording:  # the flat agent, recording which policy each step asks for
        def act(self, td, explore):
            seen.append(explore)
            return learner.low.act(td, explore=explore)

    evaluate_flat(learner.eval_env, Recording(), explore=True)
    evaluate_flat(learner.eval_env, Recording())
    assert len(seen) > 2 and seen[0] is True and seen[-1] is False and sorted(set(seen)) == [False, True]
    assert evaluate.main([str(runs["flat"]), "--episodes", "3", "--stochastic"]) == 0
    assert "3 stochastic test episodes" in capsys.readouterr().out
    _, _, info = evaluate.evaluate_run(runs["flat"], episodes=2, stochastic=True)
    assert info["stochastic"] is True
    assert evaluate.main([str(runs["lrgp0"]), "--stochastic"]) == 2
    assert "flat runs only" in capsys.readouterr().err


def test_evaluate_missing_run_dir_errors_cleanly(tmp_path):
    proc = subprocess.run([sys.executable, "evaluate.py", str(tmp_path / "nope")], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "does not exist" in proc.stderr and "nope" in proc.stderr
    assert "Traceback" not in proc.stderr


@RUNS_GROUP
def test_evaluate_other_errors(runs, tmp_path, capsys):
    # an output file in a missing directory fails before any test episode runs
    assert evaluate.main([str(runs["lrgp0"]), "--gif", str(tmp_path / "no" / "x.gif")]) == 2
    assert "--gif" in capsys.readouterr().err
    no_ckpt = tmp_path / "no_ckpt"
    no_ckpt.mkdir()
    shutil.copy(runs["lrgp0"] / "config.yaml", no_ckpt / "config.yaml")
    assert evaluate.main([str(no_ckpt)]) == 2
    assert "checkpoints/last.pt" in capsys.readouterr().err
    not_a_run = tmp_path / "empty"
    not_a_run.mkdir()
    assert evaluate.main([str(not_a_run)]) == 2
    assert "config.yaml" in capsys.readouterr().err
    assert evaluate.main([str(runs["lrgp0"]), "--episodes", "0"]) == 2
    assert "--episodes" in capsys.readouterr().err
    if not _installed("imageio"):
        assert evaluate.main([str(runs["lrgp0"]), "--mp4", str(tmp_path / "x.mp4")]) == 2
        assert "imageio" in capsys.readouterr().err
        assert not (tmp_path / "x.mp4").exists()


# --- scripts/aggregate.py -------------------------------------------------------------------------
def _table_rows(md: str) -> list[list[str]]:
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]]


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@RUNS_GROUP
def test_aggregate_two_seeds(runs, tmp_path, capsys):
    md, png = tmp_path / "results.md", tmp_path / "curve.png"
    assert aggregate.main([str(runs["lrgp0"]), str(runs["lrgp1"]), "--out", str(md), "--plot", str(png)]) == 0
    rows = _table_rows(md.read_text())
    assert len(rows) == 1  # only the seed differs: one group
    group, n, seeds, episodes, final = rows[0][:5]
    assert group == "lrgp minigrid_empty" and n == "2" and seeds == "0,1" and episodes == "20"
    finals = [float(_eval_rows(runs[k])[-1]["success_rate"]) for k in ("lrgp0", "lrgp1")]
    assert final == f"{np.mean(finals):.3f} ± {np.std(finals, ddof=1):.3f}"
    assert _is_png(png)
    capsys.readouterr()
    assert aggregate.main([str(runs["lrgp0"]), str(runs["lrgp1"]), "--group-by", "seed"]) == 0
    rows = _table_rows(capsys.readouterr().out)
    assert [r[0] for r in rows] == ["seed=0", "seed=1"] and [r[1] for r in rows] == ["1", "1"]


@needs_joblib
def test_joblib_multirun_then_aggregate(tmp_path):
    sweep = tmp_path / "multirun"
    proc = subprocess.run([sys.executable, "train.py", "-m", "hydra/launcher=joblib_local", "seed=0,1", "env.size=5",
                           "train.num_envs=1",
                           "train.episodes=10", "eval.every=5", "eval.episodes=3", "logger=none", "train.progress=none",
                           f"hydra.sweep.dir={sweep}"], cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=300)
    out = _check(proc, "train.py -m hydra/launcher=joblib_local")
    assert "Joblib.Parallel(n_jobs=2" in out + proc.stderr  # the preset's launcher ran the jobs
    job_dirs = sorted(p.parent for p in sweep.rglob("eval.csv"))
    assert len(job_dirs) == 2 and all((d / "summary.json").is_file() for d in job_dirs)
    launcher = yaml.safe_load((sweep / "multirun.yaml").read_text())["hydra"]["launcher"]
    assert launcher["_target_"].endswith("JoblibLauncher") and launcher["n_jobs"] == 2
    # threads=0 (the default): each of the 2 side-by-side jobs gets its share of the usable cores
    from lrgp_torchrl.utils import usable_cores
    for d in job_dirs:
        assert yaml.safe_load((d / "config.yaml").read_text())["threads"] == max(1, usable_cores() // 2)
    md, png = tmp_path / "results.md", tmp_path / "curve.png"
    ref = tmp_path / "ref.csv"
    ref.write_text("episode,success_rate,wall_time_s\n5,0.1,1\n10,0.4,2\n")
    assert aggregate.main([str(sweep), "--out", str(md), "--plot", str(png), "--reference", str(ref)]) == 0
    rows = _table_rows(md.read_text())
    assert len(rows) == 1 and rows[0][1] == "2" and rows[0][2] == "0,1" and rows[0][3] == "10"
    assert _is_png(png)


def _fake_run(path: Path, config: dict, episodes, success, wall=10.0):
    path.mkdir(parents=True)
    (path / "config.yaml").write_text(yaml.safe_dump(config))
    with open(path / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "env_steps", "success_rate", "wall_time_s"])
        for i, (e, s) in enumerate(zip(episodes, success)):
            w.writerow([e, 100 * e, s, wall * (i + 1) / len(episodes)])
    (path / "summary.json").write_text(json.dumps({"wall_time_s": wall, "success_auc": float(np.mean(success))}))


def _cfg(seed, high="sac", noise=None, lr=3e-4):
    c = {"algorithm": "lrgp", "seed": seed, "resume": None, "env": {"name": "minigrid_empty", "size": 15},
         "agent": {"high": {"algorithm": high, "lr": lr, "kwargs": {}}}}
    if noise is not None:
        c["agent"]["high"]["kwargs"] = {"noise": noise}
    return c


def test_aggregate_groups_and_statistics(tmp_path):
    ep = [10, 20, 30, 40]
    _fake_run(tmp_path / "a0", _cfg(0), ep, [0.1, 0.5, 0.95, 0.9], wall=100)
    _fake_run(tmp_path / "a1", _cfg(1), ep, [0.0, 0.3, 0.6, 0.7], wall=200)
    # td3 runs also change agent.high.kwargs.noise: one grouping key, not two
    _fake_run(tmp_path / "b0", _cfg(0, "td3", 0.1), ep, [0.2, 0.9, 1.0, 1.0])
    _fake_run(tmp_path / "b1", _cfg(1, "td3", 0.1), [10, 25, 40], [0.0, 0.95, 1.0])
    _fake_run(tmp_path / "sub" / "b2", _cfg(2, "td3", 0.1), ep, [0.0, 0.0, 0.9, 1.0])
    (tmp_path / "pending").mkdir()  # a run that has not evaluated yet is skipped
    (tmp_path / "pending" / "eval.csv").write_text("episode,success_rate\n")
    runs = [r for r in map(aggregate.load_run, aggregate.find_runs([tmp_path])) if r is not None]
    assert len(runs) == 5
    assert aggregate.grouping_keys(runs) == ["agent.high.algorithm"]
    groups = aggregate.group_runs(runs)
    assert [g.label for g in groups] == ["agent.high.algorithm=sac", "agent.high.algorithm=td3"]
    assert [len(g.runs) for g in groups] == [2, 3]
    sac, td3 = (aggregate.summarize(g) for g in groups)
    assert sac["final_success"] == pytest.approx((0.8, np.std([0.9, 0.7], ddof=1)))
    assert sac["n_reached"] == 1 and sac["first_reaching"][0] == 30
    assert sac["wall_time_s"][0] == pytest.approx(150)
    assert td3["n_reached"] == 3 and td3["first_reaching"][0] == pytest.approx(np.mean([20, 25, 30]))
    md = aggregate.markdown_table([sac, td3])
    rows = _table_rows(md)
    assert rows[0][5] == "30 (1/2 runs)" and rows[1][5] == "25"
    # curves on the union of evaluation episodes, interpolated; min-max band
    x, mean, lo, hi = aggregate.curve(groups[1])
    assert list(x) == [10, 20, 25, 30, 40]
    b1_at_20 = np.interp(20, [10, 25, 40], [0.0, 0.95, 1.0])
    assert mean[1] == pytest.approx(np.mean([0.9, b1_at_20, 0.0]))
    assert lo[1] == 0.0 and hi[1] == pytest.approx(0.9)
    _, _, slo, shi = aggregate.curve(groups[1], band="std")
    assert np.all(slo >= 0) and np.all(shi <= 1) and np.all(slo <= shi)
    fig = aggregate.plot_curves(groups, tmp_path / "c.png", reference=(np.array([10, 40]), np.array([0.2, 0.8])),
                                reference_label="author")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert labels == ["agent.high.algorithm=sac (n=2)", "agent.high.algorithm=td3 (n=3)", "author"]
    assert len(fig.axes[0].collections) == 2  # one spread band per group of more than one run
    assert _is_png(tmp_path / "c.png")
    by_lr = aggregate.group_runs(runs, ["agent.high.lr"])
    assert len(by_lr) == 1 and len(by_lr[0].runs) == 5
    # the pseudo-key "run": run directory names without their seed suffix (same configs, other code)
    for name, seed in (("old_s0", 0), ("old_s1", 1), ("new_s0", 0)):
        _fake_run(tmp_path / "same" / name, _cfg(seed), ep, [0.5] * 4)
    same = [aggregate.load_run(p) for p in aggregate.find_runs([tmp_path / "same"])]
    by_run = aggregate.group_runs(same, ["run"])
    assert [(g.label, len(g.runs)) for g in by_run] == [("run=new", 1), ("run=old", 2)]


def test_aggregate_metric_panels(tmp_path, capsys):
    """--metrics plots further eval.csv columns (thesis Figure 5.8: subgoals, low-level success)
    beside the success rate; evaluations without a value are left out of a run's curve."""
    for seed, sub in ((0, [15, "", 4]), (1, [13, 6, 2])):
        d = tmp_path / f"r{seed}"
        _fake_run(d, _cfg(seed), [10, 20, 30], [0.0, 0.5, 1.0])
        rows = list(csv.reader(open(d / "eval.csv")))
        rows[0].append("subgoals_success_mean")
        for row, v in zip(rows[1:], sub):
            row.append(v)
        with open(d / "eval.csv", "w", newline="") as f:
            csv.writer(f).writerows(rows)
    runs = [aggregate.load_run(tmp_path / f"r{s}") for s in (0, 1)]
    group = aggregate.group_runs(runs)[0]
    x, mean, lo, hi = aggregate.curve(group, metric="subgoals_success_mean")
    assert list(x) == [10, 20, 30]
    assert mean.tolist() == pytest.approx([14, np.mean([np.interp(20, [10, 30], [15, 4]), 6]), 3])
    assert lo[-1] == 2 and hi[0] == 15  # not clipped to [0, 1]: not a rate
    png = tmp_path / "m.png"
    assert aggregate.main([str(tmp_path), "--plot", str(png), "--metrics", "subgoals_success_mean"]) == 0
    assert _is_png(png)
    fig = aggregate.plot_curves([group], metrics=["subgoals_success_mean"])
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel() == "subgoals_success_mean"
    assert aggregate.main([str(tmp_path), "--plot", str(png), "--metrics", "no_such_column"]) == 2
    assert "no_such_column" in capsys.readouterr().err
    assert aggregate.main([str(tmp_path), "--metrics", "subgoals_success_mean"]) == 2
    assert "--plot" in capsys.readouterr().err


def test_aggregate_errors(tmp_path, capsys):
    assert aggregate.main([str(tmp_path)]) == 2
    assert "no eval.csv" in capsys.readouterr().err
    _fake_run(tmp_path / "r", _cfg(0), [10], [0.5])
    assert aggregate.main([str(tmp_path), "--group-by", "no.such.key"]) == 2
    assert "no.such.key" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("step,value\n1,2\n")
    assert aggregate.main([str(tmp_path), "--plot", str(tmp_path / "p.png"), "--reference", str(bad)]) == 2
    assert "episode" in capsys.readouterr().err
    assert aggregate.main([str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err


# --- Hydra presets --------------------------------------------------------------------------------
# Stand-ins for the schemas of plugins that are not installed here, with the fields their docs
# list (hydra-optuna-sweeper 1.2 / hydra-submitit-launcher 1.2, https://hydra.cc/docs/plugins/).
# If a plugin is installed, its real schema is used instead.
@dataclass
class _TPESampler:
    _target_: str = "optuna.samplers.TPESampler"
    seed: Optional[int] = None
    consider_prior: bool = True
    prior_weight: float = 1.0
    consider_magic_clip: bool = True
    consider_endpoints: bool = False
    n_startup_trials: int = 10
    n_ei_candidates: int = 24
    multivariate: bool = False
    warn_independent_sampling: bool = True


@dataclass
class _OptunaSweeper:
    _target_: str = "hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper"
    defaults: List[Any] = field(default_factory=lambda: [{"sampler": "tpe"}])
    sampler: Any = "???"
    direction: Any = "minimize"
    storage: Optional[Any] = None
    study_name: Optional[str] = None
    n_trials: int = 20
    n_jobs: int = 2
    search_space: Optional[Dict[str, Any]] = None
    params: Optional[Dict[str, str]] = None
    custom_search_space: Optional[str] = None


@dataclass
class _SlurmQueue:
    _target_: str = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    submitit_folder: str = "${hydra.sweep.dir}/.submitit/%j"
    timeout_min: int = 60
    cpus_per_task: Optional[int] = None
    gpus_per_node: Optional[int] = None
    tasks_per_node: int = 1
    mem_gb: Optional[int] = None
    nodes: int = 1
    name: str = "${hydra.job.name}"
    partition: Optional[str] = None
    qos: Optional[str] = None
    comment: Optional[str] = None
    constraint: Optional[str] = None
    exclude: Optional[str] = None
    gres: Optional[str] = None
    cpus_per_gpu: Optional[int] = None
    gpus_per_task: Optional[int] = None
    mem_per_gpu: Optional[str] = None
    mem_per_cpu: Optional[str] = None
    account: Optional[str] = None
    signal_delay_s: int = 120
    max_num_timeout: int = 0
    additional_parameters: Dict[str, Any] = field(default_factory=dict)
    array_parallelism: int = 256
    setup: Optional[List[str]] = None


@contextlib.contextmanager
def _plugin_schemas(*entries):
    """Register stand-in schemas (group, name, node) in Hydra's ConfigStore unless a real one
    is there, and remove them afterwards."""
    from hydra.core.config_store import ConfigStore
    from hydra.core.plugins import Plugins

    Plugins.instance()  # installed plugins register their configs now
    repo = ConfigStore.instance().repo
    added = []

    def folder(group):
        d = repo
        for part in group.split("/"):
            d = d.get(part, {})
        return d

    for group, name, node in entries:
        if f"{name}.yaml" not in folder(group):
            ConfigStore.instance().store(group=group, name=name, node=node)
            added.append((group, name))
    try:
        yield
    finally:
        for group, name in added:
            folder(group).pop(f"{name}.yaml", None)


def _compose(*overrides):
    from hydra import compose, initialize_config_dir

    from lrgp_torchrl.config import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=True)


@needs_joblib
def test_joblib_preset_extends_the_plugin_config():
    cfg = _compose("hydra/launcher=joblib_local")
    la = cfg.hydra.launcher
    assert la._target_ == "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
    assert la.n_jobs == 2 and la.prefer == "processes"
    assert "pre_dispatch" in la and "mmap_mode" in la  # the plugin's own keys come with it


def test_optuna_preset_searches_the_documented_space():
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    from lrgp_torchrl.config import validate

    raw = yaml.safe_load((ROOT / "conf" / "hydra" / "sweeper" / "optuna_lrgp.yaml").read_text())
    assert raw["defaults"][0] == "optuna" and raw["direction"] == "maximize"
    documented = {"agent.high.lr", "agent.low.lr", "lrgp.low_horizon", "exploration.decay", "agent.low.gamma"}
    assert set(raw["params"]) == documented
    assert all(k in (ROOT / "docs" / "sweeps.md").read_text() for k in documented)
    with _plugin_schemas(("hydra/sweeper", "optuna", _OptunaSweeper), ("hydra/sweeper/sampler", "tpe", _TPESampler)):
        cfg = _compose("hydra/sweeper=optuna_lrgp")
    sw = cfg.hydra.sweeper
    assert sw._target_.endswith("OptunaSweeper") and sw.direction == "maximize"
    assert sw.sampler._target_ == "optuna.samplers.TPESampler" and sw.sampler.seed == 0
    assert sw.n_trials > 0 and sw.n_jobs >= 1
    parser = OverridesParser.create()
    point = []
    for key, value in sw.params.items():
        default = OmegaConf.select(cfg, key, throw_on_missing=True)
        assert default is not None, f"{key} is not a config key"
        ov = parser.parse_override(f"{key}={value}")
        assert ov.is_sweep_override(), f"{key}: {value} is not a sweep"
        sweep = ov.value()
        if ov.is_choice_sweep():
            options = list(ov.sweep_iterator())
            assert default in options, f"{key}: default {default} outside {options}"
            point.append(f"{key}={options[-1]}")
        else:
            assert ov.is_interval_sweep()
            assert sweep.start <= default <= sweep.end, f"{key}: default {default} outside [{sweep.start}, {sweep.end}]"
            point.append(f"{key}={sweep.end}")
    # a trial's overrides give a valid config
    validate(_compose(*point))


def test_submitit_preset_keys_are_the_plugins():
    raw = yaml.safe_load((ROOT / "conf" / "hydra" / "launcher" / "submitit_slurm.yaml").read_text())
    # (no "???" placeholders: merged onto the plugin's schema a missing value becomes the default)
    assert "???" not in raw.values()
    assert raw["_target_"] == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert "partition" in raw
    assert isinstance(raw["timeout_min"], int) and isinstance(raw["cpus_per_task"], int)
    assert set(raw) <= set(_SlurmQueue.__dataclass_fields__)
    # the file has the plugin's config name: Hydra validates it against the plugin's schema
    with _plugin_schemas(("hydra/launcher", "submitit_slurm", _SlurmQueue)), pytest.warns(UserWarning, match="schema"):
        cfg = _compose("hydra/launcher=submitit_slurm", "hydra.launcher.partition=gpu")
    la = cfg.hydra.launcher
    assert la.partition == "gpu"
    assert la.timeout_min == raw["timeout_min"] and la.cpus_per_task == raw["cpus_per_task"]
    assert "mem_per_cpu" not in raw and la.mem_per_cpu is None  # the schema fills in what the file leaves out


# --- benchmarks/ speed scripts --------------------------------------------------------------------
def test_speed_benchmarks_print_their_tables(tmp_path):
    """benchmarks/lrgp_speed.py (LRGP and flat rows, every phase column, and the same rows as
    JSON), plot_speed.py on its JSON and a side by side's, update_speed.py and env_speed.py run end
    to end on tiny settings, and each names the machine in its header."""
    from lrgp_torchrl.utils import cpu_model

    speed = subprocess.run([sys.executable, "benchmarks/lrgp_speed.py", "--B", "1", "2", "--episodes", "3", "--env",
                            "minigrid_empty", "--eager", "--json", str(tmp_path / "speed.json"), "env.size=5",
                            "eval.episodes=4", "agent.low.batch_size=8", "agent.high.batch_size=8"], cwd=ROOT,
                           env=_env(), capture_output=True, text=True, timeout=240)
    out = _check(speed, "lrgp_speed.py")
    assert cpu_model() in out and f"{os.cpu_count()} cores" in out
    assert "updates eager (--eager)" in out  # the header says how the updates ran
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in out.splitlines()
            if line.startswith("| lrgp |") or line.startswith("| ddqn_her |")]
    assert [(r[0], r[1]) for r in rows] == [("lrgp", "1"), ("lrgp", "2"), ("ddqn_her", "1"), ("ddqn_her", "2")]
    assert all(len(r) == 13 and float(r[3]) > 0 for r in rows)
    assert all(float(r[11]) > 0 for r in rows), "every run did updates"  # the updates column
    record = json.loads((tmp_path / "speed.json").read_text())
    assert record["benchmark"] == "lrgp_speed" and cpu_model() in record["machine"] and record["updates"] == "eager"
    assert [(r["algo"], r["B"]) for r in record["rows"]] == [("lrgp", 1), ("lrgp", 2), ("ddqn_her", 1), ("ddqn_her", 2)]
    for r, printed in zip(record["rows"], rows):  # the JSON holds the printed table's numbers
        assert f"{r['s_per_episode']:.4f}" == printed[3]
        assert [f"{r['ms_per_episode'][k]:.2f}" for k in ("collect", "her", "expansion", "reachability", "updates",
                                                          "evaluation")] == printed[7:]
    vs_author = _module("lrgp_vs_author_script", ROOT / "benchmarks" / "vs_author.py")
    vs = vs_author.side_by_side_record({"author": [40.0, 38.0], "defaults": [18.0, 19.0], "B=1": [41.0, 39.0]},
                                       {"author": [0.12, 0.11], "defaults": [0.045, 0.047], "B=1": [0.115, 0.11]},
                                       300, ["defaults", "B=1"])
    assert vs["rounds"] == 2 and vs["overrides"] == {"defaults": [], "B=1": ["train.num_envs=1"]}
    (tmp_path / "vs.json").write_text(json.dumps(vs))
    for extra in ([], ["--vs", str(tmp_path / "vs.json")]):
        png = tmp_path / f"speed{len(extra)}.png"
        plot = subprocess.run([sys.executable, "benchmarks/plot_speed.py", "--speed", str(tmp_path / "speed.json"),
                               *extra, "--out", str(png)], cwd=ROOT, env=_env(), capture_output=True, text=True,
                              timeout=120)
        _check(plot, "plot_speed.py")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    stored = ROOT / "docs" / "results" / "speed"  # the files docs/img/speed.png is drawn from draw again
    plot = subprocess.run([sys.executable, "benchmarks/plot_speed.py", "--speed", str(stored / "lrgp_speed_2026-12-25.json"),
                           "--vs", str(stored / "vs_author_2026-12-25.json"), "--out", str(tmp_path / "stored.png")],
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    _check(plot, "plot_speed.py (stored files)")
    wrong = subprocess.run([sys.executable, "benchmarks/plot_speed.py", "--speed", str(tmp_path / "vs.json"), "--out",
                            str(tmp_path / "x.png")], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert wrong.returncode != 0 and "is not a lrgp_speed.py --json file" in wrong.stderr
    assert not (tmp_path / "x.png").exists()
    upd = subprocess.run([sys.executable, "benchmarks/update_speed.py", "--threads", "1", "--iters", "2", "--rounds",
                          "1", "--no-compile"], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=240)
    out = _check(upd, "update_speed.py")
    assert cpu_model() in out and {"ddqn", "sac", "sac-terminal"} <= {line.split()[1] for line in out.splitlines()
                                                     if line.strip().startswith("1 ")}
    envs = subprocess.run([sys.executable, "benchmarks/env_speed.py", "--steps", "20", "--envs", "minigrid_empty",
                           "--batch", "1", "4"], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    out = _check(envs, "env_speed.py")
    assert cpu_model() in out and any(line.startswith("| minigrid_empty |") for line in out.splitlines())
    draws = subprocess.run([sys.executable, "benchmarks/replay_draws.py", "env.size=5", "agent.low.batch_size=8",
                            "agent.high.batch_size=8", "agent.low.compile=false", "agent.high.compile=false",
                            "--fill", "8", "--n", "2", "--calls", "1", "--rounds", "1", "--threads", "1"],
                           cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    out = _check(draws, "replay_draws.py")
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in out.splitlines() if line.startswith("| low")
            or line.startswith("| high")]
    assert cpu_model() in out and [r[:2] for r in rows] == [["low (ddqn)", "2"], ["high (sac)", "2"]]
    assert all(float(r[2].split()[0]) > 0 and float(r[3].split()[0]) > 0 for r in rows)


# --- benchmarks/reproduce.sh and benchmarks/make_results.sh ------------------------------------------
def test_results_scripts_agree_with_the_stored_runs():
    """Each stored run of docs/results/runs is made by one job of benchmarks/reproduce.sh (unique
    names), and every run the tables of benchmarks/make_results.sh read is stored."""
    import re

    jobs = subprocess.run(["bash", "-c", 'source <(sed -n "/^jobs()/,/^}/p" benchmarks/reproduce.sh); jobs'],
                          cwd=ROOT, capture_output=True, text=True, check=True).stdout.splitlines()
    names = [line.split()[0] for line in jobs if line.strip()]
    assert len(names) == len(set(names)), "duplicate job names in reproduce.sh"
    stored = {p.name for p in (ROOT / "docs" / "results" / "runs").iterdir() if p.is_dir()}
    assert stored == set(names), (f"stored but made by no job: {sorted(stored - set(names))}; "
                                  f"jobs not stored: {sorted(set(names) - stored)}")
    # make_results.sh with an aggregate that only lists the run directories it is given
    script = (ROOT / "benchmarks" / "make_results.sh").read_text()
    script = re.sub(r"^cd .*$", "", script, flags=re.M)
    script = re.sub(r"^agg\(\) .*$", 'agg() { for a in "$@"; do case "$a" in docs/results/runs/*) echo "$a";; esac; done; }',
                    script, flags=re.M)
    read = subprocess.run(["bash", "-c", script, "make_results.sh", "docs/results/runs"], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout.split()
    assert len(read) > 50
    missing = sorted({r for r in read if not all((ROOT / r / f).is_file() for f in ("eval.csv", "summary.json", "config.yaml"))})
    assert not missing, f"make_results.sh reads runs that are not stored: {missing}"


# --- benchmarks/vs_author.py -----------------------------------------------------------------------
def test_vs_author_steady_rate_leaves_start_up_out():
    """The steady rate is the time between the first and the last evaluation over the episodes
    between them: a start-up delay before the first evaluation does not change it."""
    vs_author = _module("lrgp_vs_author_script", ROOT / "benchmarks" / "vs_author.py")
    evals = [(50, 0.0, 12.0), (100, 0.1, 17.0), (300, 0.2, 37.0)]
    assert vs_author.steady_rate(evals) == pytest.approx(0.1)
    late = [(e, s, t + 30.0) for e, s, t in evals]
    assert vs_author.steady_rate(late) == pytest.approx(0.1)
    assert np.isnan(vs_author.steady_rate(evals[:1]))


def test_vs_author_table_gives_the_ratios_of_the_medians_and_of_each_round():
    """author / ours per round divides the author's run of the same round, not the median."""
    vs_author = _module("lrgp_vs_author_script", ROOT / "benchmarks" / "vs_author.py")
    times = {"author": [40.0, 30.0], "defaults": [20.0, 10.0]}
    steady = {"author": [0.12, 0.10], "defaults": [0.04, 0.05]}
    lines = vs_author.ratio_table(times, steady, episodes=300)
    ours = [c.strip() for c in lines[-1].strip("|").split("|")]
    assert ours[0] == "ours, defaults" and ours[1] == "20.0 / 10.0" and ours[2] == "15.0"
    assert ours[4] == "2.33 (2.00 / 3.00)"  # medians 35 / 15; rounds 40 / 20 and 30 / 10
    assert ours[6] == "2.44 (3.00 / 2.00)"  # medians 0.11 / 0.045
    author = [c.strip() for c in lines[2].strip("|").split("|")]
    assert author[0] == "author's train_lrgp.py" and author[4] == "1.00 (1.00 / 1.00)"
