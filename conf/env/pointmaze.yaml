# gymnasium-robotics PointMaze (env.kwargs.maze: UMaze by default) through the gymnasium goal-env
# adapter; needs the .[robotics] extra. Not a thesis environment: SAC at both levels as on the
# Pendulum (Table A.4), with the Pendulum's learning settings (docs/results.md, "PointMaze"): gamma
# 0.98, SAC's learned alpha, one low-level update per two env steps (150 per 300-step episode; high
# level 30), no one-run pairs, the `direct` test rule. 300 steps per episode (PointMaze UMaze's own
# limit) = Hh 12 x Hl 25. Larger mazes allow more steps: raise env.high_horizon and the updates per
# episode with them (Medium, 600 steps: env.kwargs.maze=Medium env.high_horizon=24
# env.low_updates_per_episode=300 env.high_updates_per_episode=60).
defaults:
  - override /agent.low@_global_.agent.low: sac
name: pointmaze
size: null
max_steps: null        # PointMaze's own limit (300 steps for UMaze)
kwargs:
  maze: UMaze          # PointMaze_<maze>-v3: UMaze, Open, Medium, Large, ... (lrgp_torchrl.envs.make_pointmaze)
episodes: 192
gamma: 0.98
low_horizon: 25
high_horizon: 12
run_limit: actions
visited_goals: true    # the maze's wall cells lie inside the goal box (Section 4.3.4)
low_updates_per_episode: 150
high_updates_per_episode: 30
sac_fixed_alpha: false
one_run_pairs: false
test_retry: direct
