"""Small learning smoke tests: the algorithms solve a 5x5 Empty grid in a few hundred episodes.

These train for real (seconds, not minutes); the learning curves of the thesis's settings are
measured by the benchmark scripts, not here."""
import pytest
from hydra import compose, initialize_config_dir

from lrgp_torchrl.config import register_configs, validate_all
from lrgp_torchrl.training.loop import train

CONF = str(__import__("pathlib").Path(__file__).resolve().parents[1] / "conf")
register_configs()


def run(tmp_path, overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    validate_all(cfg)
    return train(cfg, tmp_path)


# one episode at a time and one torch thread: the settings these thresholds were measured with
SMALL = ["train.num_envs=1", "threads=1", "agent.low.compile=false", "agent.high.compile=false", "env.size=5", "eval.every=0", "eval.episodes=50", "logger=none", "train.progress=none",
         "agent.low.buffer_size=20000", "agent.high.buffer_size=50000"]


def test_ddqn_her_solves_a_5x5_empty_grid(tmp_path):
    summary = run(tmp_path, ["algo=ddqn_her", "train.episodes=300", *SMALL])
    assert summary["success_rate"] >= 0.9, summary


def test_lrgp_solves_a_5x5_empty_grid(tmp_path):
    summary = run(tmp_path, ["algo=lrgp", "train.episodes=400", *SMALL])
    assert summary["success_rate"] >= 0.9, summary
    assert summary["subgoals_success_mean"] is not None


def test_stop_at_success_stops_after_the_first_evaluation_that_reaches_it(tmp_path):
    import csv

    overrides = [o for o in SMALL if not o.startswith("eval.every")]
    summary = run(tmp_path, ["algo=ddqn_her", "train.episodes=2000", "eval.every=25",
                             "train.stop_at_success=0.9", *overrides])
    rows = list(csv.DictReader(open(tmp_path / "eval.csv")))
    rates = [float(r["success_rate"]) for r in rows]
    assert rates[-1] >= 0.9 and all(r < 0.9 for r in rates[:-1]), rates
    assert summary["episodes"] == int(rows[-1]["episode"]) < 2000
    assert summary["success_rate"] == rates[-1]
