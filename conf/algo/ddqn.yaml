# @package _global_
# flat baseline: DDQN (thesis Section 5.3); the flat agent is agent.low
defaults:
  - override /agent.low: ddqn
algorithm: ddqn
her:
  enabled: false
  strategy: future
  n_relabel: 1
