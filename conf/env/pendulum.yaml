# The goal Pendulum (thesis Section 5.1.2; Tables A.4 and A.5): SAC at both levels, gamma 0.2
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
