# The goal Pendulum (thesis Section 5.1.2): the env, tolerances and sparse -1/0 reward of Table A.5,
# from the bottom at rest, with learning settings that solve it (docs/results.md, "Goal Pendulum"):
# a discount of 0.98 (Table A.4: 0.2, under which being k steps from the goal is worth 0.2^k), SAC's
# learned alpha (automatic entropy tuning; Table A.4: fixed 1, whose entropy bonus outweighs the
# -1 step rewards), one low-level update per four env steps (50 per 200-step episode; high level 10;
# thesis: 5 each; LRGP learned as well as with 100 / 20 in 3 seeds at half the time, while the flat
# SAC+HER learns faster with env.low_updates_per_episode=100: docs/results.md), and no one-run pairs
# in the high-level expansion (with them the greedy proposer learns to propose the goal itself,
# which is penalised). The settings the thesis writes: env=pendulum_thesis.
defaults:
  - override /agent.low@_global_.agent.low: sac
name: pendulum
size: null
max_steps: 200
episodes: 500
gamma: 0.98
low_horizon: 15
high_horizon: 15
run_limit: actions
visited_goals: false
low_updates_per_episode: 50
high_updates_per_episode: 10
sac_fixed_alpha: false
one_run_pairs: false
test_retry: direct
