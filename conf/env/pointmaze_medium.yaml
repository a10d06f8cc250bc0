# PointMaze Medium (8x8 map, 600 steps per episode): env=pointmaze's settings (its one home, taken
# through the defaults list below) scaled to the longer episodes (Hh 24 x Hl 25 = 600 actions, the
# same one low-level update per two env steps: 300 low / 60 high per episode) and, for LRGP, the
# expansion's hindsight subgoals one run away (next_run_subgoals; not the thesis). On this maze,
# 160 episodes, 3 seeds, 500 test episodes per checkpoint: LRGP 0.615 +- 0.020 with it, 0.574 +- 0.035
# without, SAC+HER 0.565 +- 0.042 (docs/results.md, "Medium"). Needs the .[robotics] extra.
defaults:
  - pointmaze
  - _self_
kwargs:
  maze: Medium
episodes: 160
high_horizon: 24
low_updates_per_episode: 300
high_updates_per_episode: 60
next_run_subgoals: true
