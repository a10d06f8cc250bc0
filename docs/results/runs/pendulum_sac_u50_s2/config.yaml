algorithm: sac
seed: 2
device: cpu
resume: null
threads: 1
env:
  name: pendulum
  size: null
  max_steps: 200
  kwargs: {}
  episodes: 500
  num_envs: 16
  gamma: 0.98
  low_horizon: 15
  high_horizon: 15
  run_limit: actions
  visited_goals: false
  low_updates_per_episode: 50
  high_updates_per_episode: 10
  sac_fixed_alpha: false
  one_run_pairs: false
  next_run_subgoals: false
  test_retry: direct
agent:
  high:
    algorithm: sac
    gamma: 1.0
    tau: 0.005
    hidden:
    - 128
    - 128
    - 128
    - 128
    lr: 0.0003
    alpha: 1.0
    fixed_alpha: ${env.sac_fixed_alpha}
    buffer_size: 1000000
    batch_size: 256
    updates_per_episode: ${env.high_updates_per_episode}
    compile: false
    update_path: fused
    kwargs: {}
  low:
    algorithm: sac
    gamma: ${env.gamma}
    tau: 0.005
    hidden:
    - 128
    - 128
    - 128
    - 128
    lr: 0.0003
    alpha: 1.0
    fixed_alpha: ${env.sac_fixed_alpha}
    buffer_size: 500000
    batch_size: 256
    updates_per_episode: ${env.low_updates_per_episode}
    compile: false
    update_path: fused
    kwargs: {}
lrgp:
  low_horizon: 4
  high_horizon: 15
  run_limit: actions
  estimator: monte_carlo
  one_run_pairs: true
  next_run_subgoals: false
  reachability: table
  reachability_capacity: 100000
  visited_goals: false
  penalty: null
  reachability_updates: 5
  test_retry: not_allowed
  retry_noise: uniform
her:
  strategy: future
  n_relabel: 1
exploration:
  schedule: exponential
  start: 0.65
  end: 0.1
  decay: 0.9994
  points:
  - - 0
    - 1.0
  - - 2000
    - 0.1
train:
  episodes: 512
  num_envs: ${env.num_envs}
  checkpoint_every: 1000
  checkpoint_minutes: 2.0
  progress: lines
  log_every: 50
  stop_at_success: null
eval:
  every: 32
  episodes: 50
  seed_offset: 10000
logger:
  backend: none
  project: lrgp_torchrl
  kwargs: {}
