# Local parallel sweeps with hydra-joblib-launcher (installed with the project's `sweeps` extra):
#   python train.py -m hydra/launcher=joblib_local seed=0,1,2,3
#   python train.py -m hydra/launcher=joblib_local hydra.launcher.n_jobs=8 seed=0,1,2,3,4,5,6,7
# Extends the plugin's own config (hydra/launcher/joblib, JobLibLauncherConf), so a misspelt
# key fails at start-up. Each job is a separate process (loky backend); with `threads=0` (the
# default) each gets its share of the cores (cores // n_jobs, at least 1), so n_jobs jobs keep
# about the machine's cores busy.
defaults:
  - joblib
  - _self_

# concurrent jobs (-1: one per CPU core)
n_jobs: 2
# processes, not threads: each run is CPU-bound Python
prefer: processes
# print joblib's progress messages (0: quiet)
verbose: 0
