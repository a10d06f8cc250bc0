# gymnasium-robotics PointMaze (env.kwargs.maze: UMaze by default) through the
# gymnasium goal-env adapter; needs the .[robotics] extra. Not a thesis environment: SAC at both
# levels as on the Pendulum (Table A.4), and learning parameters of our choosing (not tuned):
# 300 steps per episode (PointMaze UMaze's own limit) = Hh 12 x Hl 25; larger mazes allow more steps:
# raise env.high_horizon with them. The runs in docs/results.md learn the low level's alpha:
# agent.low.fixed_alpha=false.
defaults:
  - override /agent.low@_global_.agent.low: sac
name: pointmaze
size: null
max_steps: null        # PointMaze's own limit (300 steps for UMaze)
kwargs:
  maze: UMaze          # PointMaze_<maze>-v3: UMaze, Open, Medium, Large, ... (lrgp_torchrl.envs.make_pointmaze)
episodes: 3000
gamma: 0.95
low_horizon: 25
high_horizon: 12
run_limit: actions
visited_goals: true    # the maze's wall cells lie inside the goal box (Section 4.3.4)
