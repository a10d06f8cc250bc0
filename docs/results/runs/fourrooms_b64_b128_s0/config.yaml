algorithm: lrgp
seed: 0
device: cpu
resume: null
threads: 1
env:
  name: minigrid_fourrooms
  size: 15
  max_steps: null
  kwargs: {}
  episodes: 25000
  num_envs: 64
  gamma: 1.0
  low_horizon: 4
  high_horizon: 15
  run_limit: forward
  visited_goals: true
  low_updates_per_episode: 5
  high_updates_per_episode: 5
  sac_fixed_alpha: true
  one_run_pairs: true
  next_run_subgoals: false
  test_retry: not_allowed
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
    batch_size: 128
    updates_per_episode: ${env.high_updates_per_episode}
    compile: true
    update_path: fused
    kwargs: {}
  low:
    algorithm: ddqn
    gamma: ${env.gamma}
    tau: 0.005
    hidden:
    - 128
    - 128
    - 128
    - 128
    lr: 0.0003
    alpha: 1.0
    fixed_alpha: true
    buffer_size: 500000
    batch_size: 128
    updates_per_episode: ${env.low_updates_per_episode}
    compile: true
    update_path: fused
    kwargs: {}
lrgp:
  low_horizon: ${env.low_horizon}
  high_horizon: ${env.high_horizon}
  run_limit: ${env.run_limit}
  estimator: monte_carlo
  one_run_pairs: ${env.one_run_pairs}
  next_run_subgoals: ${env.next_run_subgoals}
  reachability: table
  reachability_capacity: 100000
  visited_goals: ${env.visited_goals}
  penalty: null
  reachability_updates: 5
  test_retry: ${env.test_retry}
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
  episodes: 12000
  num_envs: ${env.num_envs}
  checkpoint_every: 1000
  checkpoint_minutes: 2.0
  progress: lines
  log_every: 500
  stop_at_success: 0.9
eval:
  every: 50
  episodes: 50
  seed_offset: 10000
logger:
  backend: none
  project: lrgp_torchrl
  kwargs: {}
