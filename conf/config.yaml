# LRGP and its flat baselines. Groups: env, algo, agent.high, agent.low, logger.
#   python train.py                                  # LRGP on Simple MiniGrid Empty 15x15
#   python train.py env=minigrid_fourrooms agent.high=td3 seed=1
#   python train.py algo=ddqn_her env.size=7 train.episodes=500
defaults:
  - config_schema
  - agent.high: sac
  - agent.low: ddqn
  - env: minigrid_empty
  - algo: lrgp
  - logger: csv
  - _self_

seed: 0
device: cpu
resume: null
# torch intra-op threads per run; 0: the cores this process may use, shared out among the jobs a
# launcher runs side by side (hydra/launcher=joblib_local with n_jobs=2 on 2 cores: 1 each)
threads: 0

train:
  episodes: ${env.episodes}
  # parallel training episodes B (one batched env; docs/results.md: B = 16 learns as well per episode
  # as B = 1 on Empty and FourRooms, and faster); the thesis's protocol is train.num_envs=1
  num_envs: 16
  checkpoint_every: 1000
  # and whenever this many minutes passed since the last one (0: off): a killed run loses at most ~2 min
  checkpoint_minutes: 2.0
  progress: auto
  log_every: 50
  # stop after the first evaluation with test success >= this (null: train all episodes)
  stop_at_success: null

eval:
  every: 50
  episodes: 50
  seed_offset: 10000

exploration:
  schedule: exponential
  start: 0.65
  end: 0.1
  decay: 0.9994

hydra:
  run:
    dir: outputs/${env.name}/${algorithm}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    # job number and overrides, shortened (with a hash) when long: see lrgp_torchrl.config.safe_dirname
    subdir: ${hydra.job.num}_${safe_dirname:${hydra.job.override_dirname}}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [resume]
