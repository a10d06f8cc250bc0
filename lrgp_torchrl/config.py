"""Structured configs (dataclasses registered in Hydra's ConfigStore) and their validation.

The YAML files under ``conf/`` extend these schemas, so a wrong key or type fails when Hydra
composes the config, and :func:`validate` rejects wrong values (a negative horizon, an unknown
estimator, an agent that cannot act in the env's action space) before anything is built.
Defaults are the thesis's (Appendix A); the author's code's choices are overrides
(``reference/original-implementation.md``).
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from typing import Any, Optional

from omegaconf import MISSING

__all__ = ["Config", "validate", "register_configs", "ConfigError", "uses_her", "load_saved_config"]

# the choices live in lrgp_torchrl/choices.py (torch-free), shared with the code that acts on them
from .choices import (AGENT_ALGORITHMS as AGENTS, BUILTIN_ENVS, CONTINUOUS_ACTION_AGENTS,  # noqa: E402
                      DISCRETE_ACTION_AGENTS, ESTIMATORS, EXPLORATION_SCHEDULES, HER_STRATEGIES, LOGGER_BACKENDS,
                      LOW_AGENT_CHOICES, PROGRAM_ALGORITHMS as ALGORITHMS, PROGRESS_MODES, REACHABILITY,
                      RETRY_NOISE, RUN_LIMITS, TEST_RETRY_RULES, UPDATE_PATHS)


def uses_her(algorithm: str) -> bool:
    """Whether ``algorithm`` relabels its low-level transitions with HER: LRGP (Section 4.3.1) and
    the ``*_her`` flat baselines (the one place this is decided)."""
    return algorithm == "lrgp" or algorithm.endswith("_her")


#: config sections only LRGP reads (the flat baselines train agent.low alone, thesis Section 5.3)
LRGP_ONLY_SECTIONS = ("agent.high", "lrgp")


def unused_overrides(algorithm: str, overrides: list[str]) -> list[str]:
    """The command-line ``overrides`` that set what ``algorithm`` does not read: for a flat baseline
    every ``agent.high...`` and ``lrgp...`` override (a group choice such as ``agent.high=td3`` or a
    value such as ``lrgp.penalty=-15``, with or without Hydra's ``+``/``++``/``~`` prefix), which
    would otherwise be ignored silently. Empty for LRGP, which reads them all."""
    if algorithm == "lrgp":
        return []
    out = []
    for o in overrides:
        key = o.lstrip("+~").split("=", 1)[0].strip()
        if any(key == s or key.startswith(s + ".") or key.startswith(s + "@") for s in LRGP_ONLY_SECTIONS):
            out.append(o)
    return out


class ConfigError(ValueError):
    """A config value is wrong; the message names the key (also ``key``, with the reason in
    ``detail``, where one key is at fault)."""

    def __init__(self, message: str, key: str | None = None, detail: str | None = None):
        super().__init__(message)
        self.key, self.detail = key, detail


@dataclass
class EnvConfig:
    name: str = MISSING
    #: grid envs: interior size N; None for envs without one
    size: Optional[int] = None
    #: time limit; None: the env's default (8N for grids, 200 for Pendulum)
    max_steps: Optional[int] = None
    #: further keyword arguments of the env (see lrgp_torchrl.envs)
    kwargs: dict = field(default_factory=dict)
    # per-env learning parameters (thesis Tables A.3 and A.5), read by the algorithm configs
    episodes: int = 5000
    #: parallel training episodes B this env trains with by default (train.num_envs reads it;
    #: the thesis's protocol is 1)
    num_envs: int = 16
    gamma: float = 1.0
    low_horizon: int = 4
    high_horizon: int = 15
    run_limit: str = "actions"
    visited_goals: bool = False
    #: network updates per training episode of each level's agent (the flat agent is the low one),
    #: read by the agent.low / agent.high configs
    low_updates_per_episode: int = 5
    high_updates_per_episode: int = 5
    #: SAC agents' alpha fixed at agent.*.alpha (thesis) or learned (automatic entropy tuning)
    sac_fixed_alpha: bool = True
    #: LRGP's one-run pairs (s_i, sgm(s_i+1), sgm(s_i+1)) in the high-level expansion (read by algo/lrgp)
    one_run_pairs: bool = True
    #: LRGP's high-level expansion keeps only hindsight subgoals one run away (read by algo/lrgp)
    next_run_subgoals: bool = False
    #: LRGP's test-time rule for proposals (lrgp.test_retry, read by algo/lrgp)
    test_retry: str = "not_allowed"


@dataclass
class AgentConfig:
    algorithm: str = MISSING
    #: discount; the low level's is env.gamma (conf/agent.low), the high level's stays 1.0 whatever the
    #: env's (the high hierarchy's gamma, Section 4.3.2; only the Bellman estimator reads it)
    gamma: float = 1.0
    tau: float = 0.005
    hidden: list = field(default_factory=lambda: [128, 128, 128, 128])
    lr: float = 3e-4
    #: SAC entropy weight (thesis: fixed 1)
    alpha: float = 1.0
    fixed_alpha: bool = True
    #: replay capacity (thesis Tables A.1/A.4: 5e5 for the low level; A.2: 1e6 for the high level)
    buffer_size: int = 500_000
    batch_size: int = 256
    #: network updates per training episode
    updates_per_episode: int = 5
    #: torch.compile the update: the fused arithmetic (below) if it applies, else the stock loss.
    #: null (default): wherever a C++ compiler is present (a failed build falls back to eager, with a
    #: warning); false: eager. The first run on a machine builds the kernels (inductor caches them on
    #: disk for later runs) and stores the compiled fused updates, which later runs load without
    #: tracing them again (lrgp_torchrl/utils/compile_cache.py; LRGP_TORCHRL_COMPILE_CACHE=0 switches
    #: that off); build times and gains: docs/speed.md, "Side by side with the author's code"
    compile: Optional[bool] = None
    #: how updates are computed: "fused" (DDQN / SAC arithmetic of lrgp_torchrl/modules/fused.py,
    #: the same losses as the stock TorchRL modules in fewer ops; other algorithms run "lean"),
    #: "lean" (the stock loss with the fused AdamW and one foreach soft update) or "stock"
    update_path: str = "fused"
    #: extra keyword arguments of the agent factory (e.g. exploration noise of TD3/DDPG)
    kwargs: dict = field(default_factory=dict)


@dataclass
class AgentsConfig:
    high: AgentConfig = field(default_factory=AgentConfig)
    low: AgentConfig = field(default_factory=AgentConfig)


@dataclass
class LRGPConfig:
    low_horizon: int = 4
    high_horizon: int = 15
    #: "actions" (thesis: a run is at most Hl actions) or "forward" (author: Hl forward moves, 2 Hl actions)
    run_limit: str = "actions"
    estimator: str = "monte_carlo"
    #: add the one-run pairs (s_i, sgm(s_i+1), sgm(s_i+1), -1) of the thesis (original: off)
    one_run_pairs: bool = True
    #: the expansion's hindsight subgoals: only the next run's end (k = i + 1; not the thesis, which
    #: keeps every i < k < j), lrgp_torchrl.data.high_level
    next_run_subgoals: bool = False
    reachability: str = "table"
    #: capacity of a continuous (tolerance) reachability table (thesis: 1e5)
    reachability_capacity: int = 100_000
    visited_goals: bool = False
    #: reward of penalised proposals; None: -(Hh + 1) (thesis; original: -Hh)
    penalty: Optional[float] = None
    #: MLP reachability: classifier updates per episode
    reachability_updates: int = 5
    #: test episodes: "not_allowed" (thesis, author: only a never-visited proposal makes the next one
    #: noisy), "penalised" (any penalised proposal does, so a deterministic policy cannot repeat it) or
    #: "direct" (push only proposals the reachability function vouches for; else the low level
    #: pursues the top goal)
    test_retry: str = "not_allowed"
    #: test episodes: how a retried proposal is drawn: "uniform" (the author's noise around the greedy
    #: proposal) or "policy" (a sample of the high agent's exploration policy)
    retry_noise: str = "uniform"


@dataclass
class HERConfig:
    """HER's goal relabelling (thesis Algorithm 2.4) of the low level's transitions. Whether it runs
    is the algorithm's: LRGP and the ``*_her`` baselines (:func:`uses_her`)."""
    strategy: str = "future"
    #: relabelled goals per real transition (thesis: one-to-one)
    n_relabel: int = 1


@dataclass
class ExplorationConfig:
    #: "exponential" (the author's eps = end + (start - end) * decay**episode) or "linear"
    schedule: str = "exponential"
    start: float = 0.65
    end: float = 0.1
    decay: float = 0.9994
    #: "linear": [[episode, eps], ...] points
    points: list = field(default_factory=lambda: [[0, 1.0], [2000, 0.1]])


@dataclass
class TrainConfig:
    #: training episodes; with B parallel episodes a run stops at the first tick at which at least this
    #: many have ended (up to B - 1 more; the episodes still running then are not counted)
    episodes: int = 5000
    #: parallel training episodes (B); conf/config.yaml sets it to env.num_envs; the thesis's protocol is 1
    num_envs: int = 16
    checkpoint_every: int = 1000
    #: also checkpoint when this many minutes of training passed since the last checkpoint (0: off),
    #: so that a run killed at any moment loses at most about this much training
    checkpoint_minutes: float = 2.0
    #: "auto": a progress bar on a terminal, plain lines otherwise; "bar", "lines", "none"
    progress: str = "auto"
    log_every: int = 50
    #: stop after the first evaluation whose test success rate is at least this (null: never);
    #: for time-to-target measurements (SB3's StopTrainingOnRewardThreshold)
    stop_at_success: Optional[float] = None


@dataclass
class EvalConfig:
    #: evaluate every this many training episodes (0: only at the end)
    every: int = 50
    episodes: int = 50
    #: the eval env's seed is seed + seed_offset
    seed_offset: int = 10_000


@dataclass
class LoggerConfig:
    #: "csv", "tensorboard", "wandb" or "none"
    backend: str = "csv"
    project: str = "lrgp_torchrl"
    kwargs: dict = field(default_factory=dict)


@dataclass
class Config:
    #: what is trained (lrgp_torchrl.choices.PROGRAM_ALGORITHMS): set by the algo group (algo=...)
    algorithm: str = MISSING
    seed: int = 0
    device: str = "cpu"
    #: a run directory to resume
    resume: Optional[str] = None
    #: torch intra-op threads; 0: the usable cores, shared out among the jobs a launcher runs side by side
    threads: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentsConfig = field(default_factory=AgentsConfig)
    lrgp: LRGPConfig = field(default_factory=LRGPConfig)
    her: HERConfig = field(default_factory=HERConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def safe_dirname(name: str, max_len: int = 120) -> str:
    """A directory name for a sweep job (the ``safe_dirname`` resolver of conf/config.yaml): ``name``
    with path separators replaced, shortened to at most ``max_len`` characters (a prefix and a hash
    of the whole) so that many overrides do not exceed the file system's 255-byte name limit."""
    import hashlib

    name = str(name).replace("/", "_").replace("\\", "_")
    if len(name) <= max_len:
        return name
    digest = hashlib.sha1(name.encode()).hexdigest()[:10]
    return f"{name[:max_len - 11]}_{digest}"


def register_configs() -> None:
    """Register the schema as ``config_schema`` (conf/config.yaml extends it) and the
    ``safe_dirname`` resolver (sweep job directories)."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("safe_dirname"):
        OmegaConf.register_new_resolver("safe_dirname", safe_dirname)

    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    # agent.high and agent.low are AgentConfig nodes of Config: the group files merge into them, so
    # their keys and types are checked without a schema entry of their own in the groups


def _fail(key: str, msg: str):
    raise ConfigError(f"config error at '{key}': {msg}", key=key, detail=msg)


def _choice(key, value, options):
    if value not in options:
        _fail(key, f"{value!r} is not one of {list(options)}")


def _positive(key, value, allow_zero=False):
    if value is None or value < 0 or (value == 0 and not allow_zero):
        _fail(key, f"must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")


def validate(cfg, choices: dict | None = None) -> None:
    """Check the values of a composed config (types were checked by the schema).

    Raises :class:`ConfigError` naming the first offending key. Imports no torch (nothing is
    built): the built-in envs' facts come from :data:`lrgp_torchrl.choices.BUILTIN_ENVS`; an env
    registered at run time (``lrgp_torchrl.envs.register_env``) is looked up in the registry."""
    _choice("algorithm", cfg.algorithm, ALGORITHMS)
    if cfg.env.name not in BUILTIN_ENVS:
        from .envs import ENVS  # a user-registered env (imports torch)

        _choice("env.name", cfg.env.name, sorted(set(ENVS) | set(BUILTIN_ENVS)))
    facts = BUILTIN_ENVS.get(cfg.env.name)
    if cfg.env.size is not None and cfg.env.size < 2:
        _fail("env.size", f"must be >= 2, got {cfg.env.size}")
    if cfg.env.max_steps is not None:
        _positive("env.max_steps", cfg.env.max_steps)
    _positive("env.num_envs", cfg.env.num_envs)
    _choice("env.test_retry", cfg.env.test_retry, TEST_RETRY_RULES)
    if not (cfg.device == "cpu" or str(cfg.device).startswith("cuda")):
        _fail("device", f"must be 'cpu' or 'cuda[:N]', got {cfg.device!r}")
    if str(cfg.device).startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            _fail("device", f"{cfg.device!r}, but this torch build or machine has no CUDA device "
                            f"(torch {torch.__version__}); use device=cpu")
    _positive("threads", cfg.threads, allow_zero=True)
    _positive("train.episodes", cfg.train.episodes)
    _positive("train.num_envs", cfg.train.num_envs)
    _positive("train.checkpoint_every", cfg.train.checkpoint_every, allow_zero=True)
    _positive("train.checkpoint_minutes", cfg.train.checkpoint_minutes, allow_zero=True)
    _positive("train.log_every", cfg.train.log_every)
    _choice("train.progress", cfg.train.progress, PROGRESS_MODES)
    if cfg.train.stop_at_success is not None and not 0.0 < cfg.train.stop_at_success <= 1.0:
        _fail("train.stop_at_success", f"must be in (0, 1] or null, got {cfg.train.stop_at_success}")
    if cfg.train.stop_at_success is not None and cfg.eval.every == 0:
        _fail("train.stop_at_success", "needs evaluations during training (eval.every > 0)")
    _positive("eval.every", cfg.eval.every, allow_zero=True)
    _positive("eval.episodes", cfg.eval.episodes)
    _choice("logger.backend", cfg.logger.backend, LOGGER_BACKENDS)
    missing = missing_logger_package(cfg.logger.backend)
    if missing is not None:
        _fail("logger.backend", missing)
    ex = cfg.exploration
    _choice("exploration.schedule", ex.schedule, EXPLORATION_SCHEDULES)
    for k in ("start", "end"):
        if not 0.0 <= getattr(ex, k) <= 1.0:
            _fail(f"exploration.{k}", f"must be in [0, 1], got {getattr(ex, k)}")
    if not 0.0 < ex.decay <= 1.0:
        _fail("exploration.decay", f"must be in (0, 1], got {ex.decay}")
    if ex.schedule == "linear":
        from .modules.exploration import EpsilonSchedule

        try:
            EpsilonSchedule("linear", points=[tuple(p) for p in ex.points])
        except (TypeError, ValueError) as err:
            _fail("exploration.points", str(err))
    for level in ("high", "low"):
        a = cfg.agent[level]
        p = f"agent.{level}"
        _choice(f"{p}.algorithm", a.algorithm, AGENTS)
        if not 0.0 <= a.gamma <= 1.0:
            _fail(f"{p}.gamma", f"must be in [0, 1], got {a.gamma}")
        if not 0.0 < a.tau <= 1.0:
            _fail(f"{p}.tau", f"must be in (0, 1], got {a.tau}")
        _positive(f"{p}.lr", a.lr)
        _positive(f"{p}.buffer_size", a.buffer_size)
        _positive(f"{p}.batch_size", a.batch_size)
        _positive(f"{p}.updates_per_episode", a.updates_per_episode, allow_zero=True)
        _choice(f"{p}.update_path", a.update_path, UPDATE_PATHS)
        if a.algorithm == "sac":
            _positive(f"{p}.alpha", a.alpha)  # SAC keeps log(alpha)
        if not a.hidden or any((not isinstance(h, int)) or h < 1 for h in a.hidden):
            _fail(f"{p}.hidden", f"must be a non-empty list of positive ints, got {list(a.hidden)}")
    h = cfg.her
    _choice("her.strategy", h.strategy, HER_STRATEGIES)
    _positive("her.n_relabel", h.n_relabel)
    if cfg.algorithm == "lrgp":
        lr = cfg.lrgp
        _positive("lrgp.low_horizon", lr.low_horizon)
        _positive("lrgp.high_horizon", lr.high_horizon)
        _choice("lrgp.run_limit", lr.run_limit, RUN_LIMITS)
        _choice("lrgp.estimator", lr.estimator, ESTIMATORS)
        _choice("lrgp.reachability", lr.reachability, REACHABILITY)
        _choice("lrgp.test_retry", lr.test_retry, TEST_RETRY_RULES)
        _choice("lrgp.retry_noise", lr.retry_noise, RETRY_NOISE)
        _positive("lrgp.reachability_capacity", lr.reachability_capacity)
        _positive("lrgp.reachability_updates", lr.reachability_updates, allow_zero=True)
        if lr.penalty is not None and lr.penalty >= 0:
            _fail("lrgp.penalty", f"is the (negative) reward of a penalised proposal, got {lr.penalty}; "
                                  f"null gives the thesis's -(Hh + 1)")
    flat = cfg.algorithm.removesuffix("_her")
    if cfg.algorithm != "lrgp" and cfg.agent.low.algorithm != flat:
        _fail("agent.low.algorithm", f"algo={cfg.algorithm} trains the flat agent agent.low, which must be "
                                     f"{flat!r}, got {cfg.agent.low.algorithm!r}")
    if choices:  # Hydra's group choices: a group file must not be contradicted by an override
        algo = choices.get("algo")
        if algo is not None and algo != cfg.algorithm:
            _fail("algorithm", f"is set by the algo group (algo={algo}); choose the algorithm with "
                               f"algo={cfg.algorithm}, not by overriding 'algorithm'")
        for level in ("high", "low"):
            chosen = choices.get(f"agent.{level}")
            if chosen is not None and chosen != cfg.agent[level].algorithm:
                _fail(f"agent.{level}", f"selected {chosen!r} but its config says algorithm "
                                        f"{cfg.agent[level].algorithm!r}")
    if facts is not None:
        _check_env_facts(cfg, facts)


def _check_env_facts(cfg, facts) -> None:
    """The combinations a built-in env rules out, from its facts alone (no env is built)."""
    name = cfg.env.name
    if cfg.env.size is not None and not facts.sized:
        _fail("env.size", f"{name} has no grid size (set it to null)")
    if cfg.algorithm == "lrgp" and cfg.lrgp.run_limit == "forward" and not facts.forward_action:
        _fail("lrgp.run_limit", f"'forward' counts forward moves, and {name} has no forward action; use 'actions'")
    _check_low_agent(cfg, name, facts.discrete_actions)
    if cfg.algorithm == "lrgp" and cfg.agent.high.algorithm == "ddqn" and not facts.discrete_goals:
        _fail("agent.high.algorithm", f"'ddqn' proposes goals over discrete cells; {name}'s goal space is continuous")
    if facts.extra is not None:
        missing = [pkg for module, pkg in _EXTRA_MODULES[facts.extra] if importlib.util.find_spec(module) is None]
        if missing:
            _fail("env", f"{name} needs {' and '.join(missing)} (not installed): pip install -e '.[{facts.extra}]'")


#: (module, package) pairs each optional extra of pyproject.toml provides (for the env facts' ``extra``)
_EXTRA_MODULES = {"robotics": (("gymnasium_robotics", "gymnasium-robotics"), ("mujoco", "mujoco"))}


def _check_low_agent(cfg, env_name: str, discrete_actions: bool) -> None:
    """The low (or flat) agent must act in the env's action space."""
    low = cfg.agent.low.algorithm
    if cfg.algorithm == "lrgp":
        key, what = "agent.low.algorithm", f"{low!r}"
    else:  # a flat baseline: the user chose the agent through algo=
        key, what = "algorithm", f"algo={cfg.algorithm} (its flat agent agent.low={low!r})"
    ok = DISCRETE_ACTION_AGENTS if discrete_actions else CONTINUOUS_ACTION_AGENTS
    if low not in ok:
        kind = "discrete" if discrete_actions else "continuous"
        alt = ([f"algo={a}" for a in ALGORITHMS if a != "lrgp" and a.removesuffix("_her") in ok] if cfg.algorithm != "lrgp"
               else [f"agent.low={a}" for a in LOW_AGENT_CHOICES if a in ok])
        _fail(key, f"{what} cannot act in {env_name}'s {kind} action space; use {' or '.join(alt)}")


def missing_logger_package(backend: str) -> str | None:
    """What to install for a logger backend whose package (tensorboard, wandb: optional extras of
    the same name) is missing; None if nothing is."""
    if backend not in ("tensorboard", "wandb"):
        return None
    if importlib.util.find_spec(backend) is not None:
        return None
    return f"{backend!r} is not installed: pip install -e '.[{backend}]', or use logger=csv"


def check_agents_fit_env(cfg, env) -> None:
    """The low (or flat) agent must act in the env's action space; the high agent proposes goals
    (any algorithm can: continuous ones through discretisation, ddqn over the cells of a
    discrete goal space only). For envs that :func:`validate` has no facts of (registered at run time)."""
    from torchrl.data import Categorical, OneHot

    _check_low_agent(cfg, cfg.env.name, isinstance(env.action_spec, (Categorical, OneHot)))
    if cfg.algorithm == "lrgp" and cfg.agent.high.algorithm == "ddqn" and not env.goal_space.discrete:
        _fail("agent.high.algorithm", f"'ddqn' proposes goals over discrete cells; {cfg.env.name}'s goal space is continuous")


def validate_all(cfg, choices: dict | None = None) -> None:
    """:func:`validate` (torch-free: most errors answer before torch loads), then the checks that
    need the env (built once, unbatched, cheaply): its options, and that each agent can act in its
    action space."""
    validate(cfg, choices)
    from .envs import make_env
    from .training.builders import env_kwargs

    try:
        env = make_env(cfg.env.name, batch_size=(1,), seed=0, **env_kwargs(cfg))
    except (TypeError, ValueError, ImportError) as err:  # ImportError: an env of an optional extra
        raise ConfigError(f"config error at 'env': {err}") from err
    if cfg.env.name not in BUILTIN_ENVS:  # built-in envs were checked from their facts by validate()
        check_agents_fit_env(cfg, env)
    env.close(raise_if_closed=False)


#: the keys a resume may override: how long, how often to evaluate / checkpoint / report, threads
RESUME_OVERRIDABLE = ("train.episodes", "train.checkpoint_every", "train.checkpoint_minutes", "train.progress", "train.log_every",
                      "train.stop_at_success",
                      "eval.every", "threads", "logger.kwargs",
                      # evaluation-only rules: they change no training state
                      "lrgp.test_retry", "lrgp.retry_noise")


#: config groups and the saved key that records each one's choice (a resume may repeat, not change them)
RESUME_GROUPS = {"env": "env.name", "algo": "algorithm", "logger": "logger.backend",
                 "agent.high": "agent.high.algorithm", "agent.low": "agent.low.algorithm"}


def _saved_group_choices(run_dir) -> dict:
    """The config-group choices a run was started with (Hydra's own record, ``.hydra/hydra.yaml``:
    a group file's name, e.g. ``env=pendulum_thesis``, need not be the ``env.name`` it sets); empty
    where the run has no such record (:data:`RESUME_GROUPS` then says which saved key to compare)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    record = run_dir / ".hydra" / "hydra.yaml"
    if not record.is_file():
        return {}
    try:
        choices = OmegaConf.select(OmegaConf.load(record), "hydra.runtime.choices", default=None)
    except (OmegaConfBaseException, OSError, ValueError):
        return {}
    return {k: str(v) for k, v in (OmegaConf.to_container(choices) if choices is not None else {}).items()
            if k in RESUME_GROUPS}


def _same_as_saved(original, override: str, key: str) -> bool:
    """Whether ``key=value`` sets ``key`` to the value it already has in the saved config."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    if override.startswith("~") or "=" not in override:
        return False
    try:
        value = OmegaConf.select(OmegaConf.from_dotlist([override.lstrip("+")]), key)
        saved = OmegaConf.select(original, key, default=None, throw_on_missing=False)
    except (OmegaConfBaseException, ValueError):
        return False
    if OmegaConf.is_config(value) or OmegaConf.is_config(saved):
        value = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        saved = OmegaConf.to_container(saved, resolve=True) if OmegaConf.is_config(saved) else saved
    if isinstance(saved, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return value == saved


def load_saved_config(path):
    """The config a run saved (``<run dir>/config.yaml``) on the current schema. Keys of older
    versions are mapped: ``her.enabled`` (now decided by the algorithm: :func:`uses_her`; a saved
    value that disagrees is refused) and ``agent.*.fused`` (now ``agent.*.update_path``)."""
    from omegaconf import OmegaConf

    saved = OmegaConf.load(path)
    her = saved.get("her")
    if her is not None and "enabled" in her:
        if bool(her.enabled) != uses_her(str(saved.get("algorithm", "lrgp"))):
            _fail("her.enabled", f"{path} says {her.enabled} for algorithm={saved.get('algorithm')!r}, which "
                                 f"this version cannot run (HER is on for lrgp and the *_her baselines only)")
        del her["enabled"]
    for level in ("high", "low"):
        agent = OmegaConf.select(saved, f"agent.{level}")
        if agent is not None and "fused" in agent:
            agent.update_path = "fused" if agent.fused else "lean"
            del agent["fused"]
    return OmegaConf.merge(OmegaConf.structured(Config), saved)


def resolve_resume(cfg, output_dir: str, overrides: list[str]):
    """The config and run directory of this invocation. Without ``resume``: ``cfg`` and Hydra's
    output dir. With ``resume=<run dir>``: the saved config of that run, with this command's
    plain ``key=value`` overrides applied (e.g. ``train.episodes=20000``), and that run dir.
    Overrides of :data:`RESUME_OVERRIDABLE` keys apply; any other override (a config group
    included) must repeat the saved value (the run's original command line may be given again),
    and a changed one is refused, naming it."""
    from pathlib import Path

    from omegaconf import OmegaConf

    if not cfg.resume:
        return cfg, output_dir
    run_dir = Path(cfg.resume)
    saved = run_dir / "config.yaml"
    if not saved.is_file() or not (run_dir / "checkpoints" / "last.pt").is_file():
        raise FileNotFoundError(f"resume={cfg.resume!r}: not a run directory with config.yaml and "
                                f"checkpoints/last.pt")
    original = load_saved_config(saved)
    group_choices = _saved_group_choices(run_dir)
    keep = []
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if key == "resume":
            continue
        if key in RESUME_GROUPS:
            # the command the run was started with may be repeated: a group choice equal to the saved one is fine
            value = o.split("=", 1)[1] if "=" in o else None
            saved_value = group_choices.get(key, OmegaConf.select(original, RESUME_GROUPS[key]))
            if value != saved_value:
                _fail(key, f"a resumed run keeps its config groups; '{o}' would change {RESUME_GROUPS[key]} "
                           f"from {saved_value!r}")
            continue
        if not any(key == k or key.startswith(k + ".") for k in RESUME_OVERRIDABLE):
            if _same_as_saved(original, o, key):
                continue  # the original command repeated
            was = OmegaConf.select(original, key, default="<unset>")
            _fail(key, f"a resumed run keeps the settings it was trained with (its checkpoint holds their "
                       f"state): '{o}' would change it from {was!r}; a resume may change only "
                       f"{', '.join(RESUME_OVERRIDABLE)}")
        keep.append(o.lstrip("+"))
    merged = OmegaConf.merge(original, OmegaConf.from_dotlist(keep))
    merged.resume = str(run_dir)
    return merged, str(run_dir)
