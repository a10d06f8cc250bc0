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

# Every key's default and meaning is in one place, the schema (lrgp_torchrl/config.py); this file and the
# group files set only what differs from it. `python train.py --cfg job` prints the whole composed config.
# The defaults a newcomer gets: parallel training episodes (train.num_envs, from env.num_envs: 64 on the
# grids, 16 on the continuous envs; the thesis's protocol is train.num_envs=1), torch threads = the
# usable cores (threads=0), a checkpoint every 2 minutes.
train:
  episodes: ${env.episodes}
  num_envs: ${env.num_envs}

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
