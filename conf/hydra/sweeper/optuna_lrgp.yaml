# Hyperparameter search with hydra-optuna-sweeper (not installed by default: `pip install -e
# ".[optuna]"` or `pip install hydra-optuna-sweeper`). train.py returns the area under the
# test-success curve (summary.json's success_auc: the mean test success over all evaluations),
# so "maximize" finds settings that learn fast *and* well.
#   python train.py -m hydra/sweeper=optuna_lrgp env=minigrid_fourrooms train.episodes=3000
#   python train.py -m hydra/sweeper=optuna_lrgp hydra/launcher=joblib_local hydra.sweeper.n_trials=40
#   python train.py -m hydra/sweeper=optuna_lrgp 'agent.high.lr=tag(log, interval(1e-4, 1e-2))' lrgp.low_horizon=4
# (a sweep on the command line replaces that key's range below; a plain value fixes the key and
# takes it out of the search)
# Extends the plugin's config (hydra/sweeper/optuna, with its TPE sampler), so a misspelt key
# fails at start-up. See https://hydra.cc/docs/plugins/optuna_sweeper for the options.
defaults:
  - optuna
  - _self_

direction: maximize
# a name and a storage (e.g. sqlite:///optuna_lrgp.db) make the study resumable and shareable
study_name: lrgp
storage: null
# trials in all, and trials launched at once (with hydra/launcher=joblib_local they run in parallel)
n_trials: 30
n_jobs: 2
sampler:
  seed: 0
  # the first trials sample at random before TPE models the results
  n_startup_trials: 10

# The search space, in Hydra's override grammar: interval(a, b) is uniform on [a, b] (float
# bounds: a float), tag(log, interval(a, b)) log-uniform, choice(...) categorical. The thesis's
# MiniGrid defaults (Appendix A) lie inside each range.
params:
  # learning rates of the goal proposer and of the low agent (thesis: 3e-4 for both)
  agent.high.lr: tag(log, interval(1.0e-4, 3.0e-3))
  agent.low.lr: tag(log, interval(1.0e-4, 3.0e-3))
  # Hl, the run length of the low agent (thesis: 4 on MiniGrid 15x15)
  lrgp.low_horizon: choice(2, 3, 4, 5, 6, 8)
  # decay of the exploration epsilon per episode (eps = end + (start - end) * decay**episode;
  # author: 0.9994, eps about 0.13 after 5000 episodes)
  exploration.decay: interval(0.998, 0.9998)
  # the low agent's discount (thesis, MiniGrid: 1; for env=pendulum, whose thesis value is 0.2,
  # give its range on the command line: 'agent.low.gamma=interval(0.1, 0.5)')
  agent.low.gamma: interval(0.9, 1.0)
