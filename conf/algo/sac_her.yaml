# @package _global_
# flat baseline: SAC + HER (thesis Section 5.3); the flat agent is agent.low
defaults:
  - override /agent.low: sac
algorithm: sac_her
