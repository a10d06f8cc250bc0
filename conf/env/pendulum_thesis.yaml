# The goal Pendulum with the settings the thesis writes (Section 5.1.2; Tables A.4 and A.5): SAC at
# both levels with gamma 0.2, a fixed alpha of 1 and 5 updates per episode per level, Hl = Hh = 15,
# 10,000 episodes. `python train.py env=pendulum_thesis train.num_envs=1` is the thesis's protocol;
# docs/results.md ("Goal Pendulum") has what these settings give here: no method learns.
# env=pendulum has the settings that work (same env, same tolerances, same sparse reward).
defaults:
  - override /agent.low@_global_.agent.low: sac
name: pendulum
size: null
max_steps: 200
episodes: 10000
gamma: 0.2
low_horizon: 15
high_horizon: 15
run_limit: actions
visited_goals: false
low_updates_per_episode: 5
high_updates_per_episode: 5
sac_fixed_alpha: true
one_run_pairs: true
