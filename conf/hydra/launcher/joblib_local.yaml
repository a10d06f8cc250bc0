# Local parallel sweeps with hydra-joblib-launcher (installed with the project's `sweeps` extra):
#   python train.py -m hydra/launcher=joblib_local seed=0,1,2,3
#   python train.py -m hydra/launcher=joblib_local hydra.launcher.n_jobs=8 seed=0,1,2,3,4,5,6,7
# Extends the plugin's own config (hydra/launcher/joblib, JobLibLauncherConf), so a misspelt
# key fails at start-up. Each job is a separate process (loky backend) that runs with `threads`
# torch threads (1 by default), so n_jobs jobs keep about n_jobs cores busy.
defaults:
  - joblib
  - _self_

# concurrent jobs (-1: one per CPU core)
n_jobs: 2
# processes, not threads: each run is CPU-bound Python
prefer: processes
# print joblib's progress messages (0: quiet)
verbose: 0
