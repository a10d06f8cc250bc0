"""Config validation in-process: every documented key's bad value is refused by
``validate`` / ``validate_all`` with a ConfigError naming the key, before anything is built;
validation imports no torch (a typo answers before torch loads)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from lrgp_torchrl.choices import BUILTIN_ENVS
from lrgp_torchrl.config import ConfigError, register_configs, validate, validate_all

REPO = Path(__file__).resolve().parents[1]
register_configs()


def composed(*overrides):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=False)


#: name -> (overrides, the key the error must name)
BAD_VALUES = {
    "device": (["device=tpu"], "device"),
    "threads": (["threads=-1"], "threads"),
    "train.episodes": (["train.episodes=0"], "train.episodes"),
    "train.num_envs": (["train.num_envs=0"], "train.num_envs"),
    "env.num_envs": (["env.num_envs=0"], "env.num_envs"),
    "train.checkpoint_every": (["train.checkpoint_every=-1"], "train.checkpoint_every"),
    "train.checkpoint_minutes": (["train.checkpoint_minutes=-1"], "train.checkpoint_minutes"),
    "train.progress": (["train.progress=fancy"], "train.progress"),
    "train.log_every": (["train.log_every=0"], "train.log_every"),
    "train.stop_at_success": (["train.stop_at_success=0"], "train.stop_at_success"),
    "eval.every": (["eval.every=-5"], "eval.every"),
    "eval.episodes": (["eval.episodes=0"], "eval.episodes"),
    "exploration.schedule": (["exploration.schedule=cosine"], "exploration.schedule"),
    "exploration.start": (["exploration.start=1.5"], "exploration.start"),
    "exploration.end": (["exploration.end=-0.1"], "exploration.end"),
    "exploration.decay": (["exploration.decay=0"], "exploration.decay"),
    "exploration.points": (["exploration.schedule=linear", "exploration.points=[[0,1],[10]]"], "exploration.points"),
    "logger.backend": (["logger.backend=mlflow"], "logger.backend"),
    **{f"agent.{lvl}.{k}": ([f"agent.{lvl}.{k}={v}"], f"agent.{lvl}.{k}")
       for lvl in ("high", "low")
       for k, v in (("algorithm", "ppo"), ("gamma", "1.5"), ("tau", "0"), ("lr", "0"), ("buffer_size", "0"),
                    ("batch_size", "0"), ("updates_per_episode", "-1"), ("hidden", "[]"))},
    "agent.high.alpha": (["agent.high.alpha=0"], "agent.high.alpha"),
    "agent.low.alpha": (["env=pendulum", "agent.low.alpha=-1"], "agent.low.alpha"),
    "agent.low.hidden_zero": (["agent.low.hidden=[0,4]"], "agent.low.hidden"),
    "her.strategy": (["her.strategy=past"], "her.strategy"),
    "her.n_relabel": (["her.n_relabel=0"], "her.n_relabel"),
    "lrgp.low_horizon": (["lrgp.low_horizon=0"], "lrgp.low_horizon"),
    "lrgp.high_horizon": (["lrgp.high_horizon=-1"], "lrgp.high_horizon"),
    "lrgp.run_limit": (["lrgp.run_limit=steps"], "lrgp.run_limit"),
    "lrgp.estimator": (["lrgp.estimator=td"], "lrgp.estimator"),
    "lrgp.reachability": (["lrgp.reachability=oracle"], "lrgp.reachability"),
    "lrgp.reachability_capacity": (["lrgp.reachability_capacity=0"], "lrgp.reachability_capacity"),
    "lrgp.reachability_updates": (["lrgp.reachability_updates=-1"], "lrgp.reachability_updates"),
    "lrgp.penalty": (["lrgp.penalty=1"], "lrgp.penalty"),
    "lrgp.test_retry": (["lrgp.test_retry=always"], "lrgp.test_retry"),
    "lrgp.retry_noise": (["lrgp.retry_noise=gaussian"], "lrgp.retry_noise"),
    "env.name": (["env.name=nope"], "env.name"),
    "env.size": (["env.size=1"], "env.size"),
    "env.size_on_pendulum": (["env=pendulum", "env.size=7"], "env.size"),
    "env.max_steps": (["env.max_steps=0"], "env.max_steps"),
    "env.low_horizon": (["env.low_horizon=0"], "lrgp.low_horizon"),
    "env.gamma": (["env.gamma=2"], "agent.low.gamma"),
    "env.episodes": (["env.episodes=0"], "train.episodes"),
    "env.test_retry": (["algo=ddqn", "env.test_retry=sometimes"], "env.test_retry"),
    "env.low_updates_per_episode": (["env.low_updates_per_episode=-2"], "agent.low.updates_per_episode"),
    # combinations the env rules out, caught without building it
    "forward_run_limit_on_pendulum": (["env=pendulum", "lrgp.run_limit=forward"], "lrgp.run_limit"),
    "ddqn_low_on_pendulum": (["env=pendulum", "agent.low=ddqn"], "agent.low.algorithm"),
    "ddqn_high_on_pendulum": (["env=pendulum", "agent.high=ddqn"], "agent.high.algorithm"),
    "sac_on_minigrid": (["algo=sac"], "algorithm"),
    "ddqn_her_on_pendulum": (["algo=ddqn_her", "env=pendulum"], "algorithm"),
    "update_path_unknown": (["agent.low.update_path=faster"], "agent.low.update_path"),
    "flat_agent_not_the_algo": (["algo=sac", "env=pendulum", "agent.low.algorithm=td3"], "agent.low.algorithm"),
}


@pytest.mark.parametrize("name", list(BAD_VALUES))
def test_every_bad_value_is_refused_naming_its_key(name):
    overrides, key = BAD_VALUES[name]
    cfg = composed(*overrides)
    with pytest.raises(ConfigError) as info:
        validate(cfg)
    assert info.value.key == key or f"'{key}'" in str(info.value), str(info.value)


def test_group_choice_contradicted_by_an_override_is_refused():
    cfg = composed("agent.high=td3", "agent.high.algorithm=sac")
    with pytest.raises(ConfigError, match="agent.high"):
        validate(cfg, choices={"agent.high": "td3", "agent.low": "ddqn"})


@pytest.mark.parametrize("overrides", [[], ["env=minigrid_fourrooms", "agent.high=td3"], ["env=pendulum"],
                                       ["algo=sac_her", "env=pendulum"], ["algo=ddqn_her"]])
def test_good_configs_pass(overrides):
    validate_all(composed(*overrides))


def test_pointmaze_medium_is_pointmaze_on_the_medium_maze():
    """``env=pointmaze_medium`` takes env=pointmaze's settings (its one home) and changes only the
    maze, the horizons and update counts scaled to 600 steps, and the expansion's hindsight subgoals."""
    base, medium = composed("env=pointmaze"), composed("env=pointmaze_medium")
    changed = {k: (base.env[k], medium.env[k]) for k in base.env if base.env[k] != medium.env[k]}
    assert changed == {"kwargs": ({"maze": "UMaze"}, {"maze": "Medium"}), "episodes": (192, 160),
                       "high_horizon": (12, 24), "low_updates_per_episode": (150, 300),
                       "high_updates_per_episode": (30, 60), "next_run_subgoals": (False, True)}
    assert medium.env.high_horizon * medium.env.low_horizon == 600  # PointMaze Medium's own limit
    assert medium.agent.low.algorithm == "sac" and medium.lrgp.next_run_subgoals is True


def test_parallel_episodes_default_to_the_envs_and_an_override_wins():
    """``train.num_envs`` reads the env's default B (``env.num_envs``); ``train.num_envs=N`` on the
    command line replaces it, whatever the env says."""
    assert composed("env=minigrid_empty", "env.num_envs=3").train.num_envs == 3
    assert composed("env=minigrid_empty", "env.num_envs=3", "train.num_envs=1").train.num_envs == 1
    for name in ("minigrid_empty", "minigrid_fourrooms", "pendulum", "pointmaze"):
        cfg = composed(f"env={name}")
        assert cfg.train.num_envs == cfg.env.num_envs >= 1


def test_a_bad_value_fails_before_torch_is_imported(tmp_path):
    """The program's config check runs before torch is imported: ``-X importtime`` lists every
    module imported, and torch is not among them."""
    env = {**os.environ, "RL_LOGGING_LEVEL": "WARNING"}
    res = subprocess.run([sys.executable, "-X", "importtime", "train.py", "env=pendulum", "lrgp.run_limit=forward",
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert "config error at 'lrgp.run_limit'" in res.stderr and "Traceback" not in res.stderr
    imported = {line.rsplit("|", 1)[-1].strip() for line in res.stderr.splitlines() if line.startswith("import time")}
    assert "hydra" in imported and "torch" not in imported and "torchrl" not in imported
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name", sorted(BUILTIN_ENVS))
def test_the_built_in_envs_facts_are_those_of_the_built_envs(name):
    """validate() checks the agents and settings of a built-in env from its facts, without
    building it (validate_all does not check them again): the facts must be the env's own."""
    import inspect

    from torchrl.data import Categorical, OneHot

    from lrgp_torchrl.envs import ENVS, make_env

    facts = BUILTIN_ENVS[name]
    if facts.extra is not None:
        pytest.importorskip("gymnasium_robotics")
    env = make_env(name, batch_size=(1,), seed=0)
    assert isinstance(env.action_spec, (Categorical, OneHot)) == facts.discrete_actions
    assert env.goal_space.discrete == facts.discrete_goals
    assert (env.forward_action is not None) == facts.forward_action
    factory = ENVS[name][0]
    target = env.__class__.__init__ if name == "pendulum" else (factory.__init__ if isinstance(factory, type) else factory)
    assert ("size" in inspect.signature(target).parameters) == facts.sized
    env.close(raise_if_closed=False)


def _yaml_files_and_schema_paths():
    """Every conf/ YAML file but the env group's, with the schema path its keys live under ('' for
    the root). An env file is that env's whole table of learning parameters (thesis Tables A.3 and
    A.5, or ours, documented in it), written out in full so that it reads as one table and a change
    of a schema default cannot alter a published setting unseen."""
    conf = Path(__file__).resolve().parents[1] / "conf"
    yield conf / "config.yaml", ""
    for group, path in (("agent.high", "agent.high"), ("agent.low", "agent.low"), ("algo", ""),
                        ("logger", "logger")):
        for f in sorted((conf / group).glob("*.yaml")):
            yield f, path


def _leaves(tree: dict, prefix=""):
    for key, value in tree.items():
        if key in ("defaults", "hydra") and not prefix:
            continue
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and value:
            yield from _leaves(value, full)
        else:
            yield full, value


@pytest.mark.parametrize("path,where", list(_yaml_files_and_schema_paths()),
                         ids=lambda x: f"{x.parent.name}/{x.name}" if isinstance(x, Path) else None)
def test_yaml_files_do_not_restate_the_schema_defaults(path, where):
    """Each default has one home, the schema in lrgp_torchrl/config.py: a conf/ YAML file sets only
    what its choice changes (or interpolates), so that a default changed there is changed everywhere."""
    from omegaconf import OmegaConf

    from lrgp_torchrl.config import Config

    schema = OmegaConf.to_container(OmegaConf.structured(Config), resolve=False, throw_on_missing=False)
    absent = object()

    def default_at(full):
        node = schema
        for part in full.split("."):
            if not isinstance(node, dict) or part not in node:
                return absent
            node = node[part]
        return node

    restated = []
    for key, value in _leaves(OmegaConf.to_container(OmegaConf.load(path), resolve=False)):
        full = f"{where}.{key}" if where else key
        if isinstance(value, str) and value.startswith("${"):
            continue  # an interpolation: the value comes from elsewhere
        default = default_at(full)
        if default is not absent and value == default:
            restated.append(f"{full}: {value!r}")
    assert not restated, f"{path.name} restates schema defaults: {restated}"


def test_a_run_saved_by_an_older_version_loads_on_the_current_schema(tmp_path):
    """``her.enabled`` (now the algorithm's) and ``agent.*.fused`` (now ``agent.*.update_path``) of
    configs saved before are mapped; a saved HER setting this version cannot run is refused."""
    from omegaconf import OmegaConf

    from lrgp_torchrl.config import load_saved_config

    old = OmegaConf.to_container(composed("algo=ddqn_her"), resolve=True)
    old["her"]["enabled"] = True
    old["agent"]["low"]["fused"] = False
    del old["agent"]["low"]["update_path"]
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(old))
    cfg = load_saved_config(tmp_path / "config.yaml")
    assert "enabled" not in cfg.her and cfg.agent.low.update_path == "lean" and cfg.algorithm == "ddqn_her"
    validate(cfg)
    old["her"]["enabled"] = False  # ddqn_her without HER: not a run this version has
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(old))
    with pytest.raises(ConfigError, match="her.enabled"):
        load_saved_config(tmp_path / "config.yaml")


@pytest.mark.parametrize("algorithm, overrides, unused", [
    ("ddqn_her", ["agent.high=td3", "seed=1", "agent.low.lr=1e-3", "lrgp.penalty=-15", "+agent.high.kwargs.x=1",
                  "lrgp_x=1", "agent.highest=2"], ["agent.high=td3", "lrgp.penalty=-15", "+agent.high.kwargs.x=1"]),
    ("ddqn", ["~agent.high.hidden", "her.n_relabel=4"], ["~agent.high.hidden"]),
    ("lrgp", ["agent.high=td3", "lrgp.penalty=-15"], []),  # LRGP reads both sections
])
def test_overrides_a_flat_baseline_does_not_read_are_named(algorithm, overrides, unused):
    from lrgp_torchrl.config import unused_overrides

    assert unused_overrides(algorithm, overrides) == unused


def test_train_notes_the_high_level_overrides_of_a_flat_run(tmp_path):
    """A flat baseline with agent.high/lrgp overrides runs (a sweep may pair it with them) and says
    they have no effect; without such overrides it says nothing."""
    def run(*extra):
        return subprocess.run([sys.executable, "train.py", "algo=ddqn_her", "env.size=5", "train.episodes=2",
                               "train.num_envs=2", "eval.episodes=2", "agent.low.batch_size=8", "logger=none",
                               "train.progress=none", "agent.low.compile=false", *extra,
                               f"hydra.run.dir={tmp_path / str(len(extra))}"],
                              cwd=REPO, capture_output=True, text=True, timeout=300,
                              env={**os.environ, "RL_LOGGING_LEVEL": "WARNING"})
    noted = run("agent.high=td3", "lrgp.penalty=-15")
    assert noted.returncode == 0, noted.stderr[-2000:]
    assert ("note: algo=ddqn_her is a flat baseline with no high level; agent.high=td3 lrgp.penalty=-15 have no "
            "effect on it") in noted.stderr
    plain = run()
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert "no effect" not in plain.stderr
