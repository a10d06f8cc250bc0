# @package _global_
# Learning Recursive Goal Proposal (thesis Chapter 4)
algorithm: lrgp
lrgp:
  low_horizon: ${env.low_horizon}      # Hl
  high_horizon: ${env.high_horizon}    # Hh
  run_limit: ${env.run_limit}          # actions | forward
  estimator: monte_carlo               # monte_carlo | bellman (Section 4.3.2)
  one_run_pairs: ${env.one_run_pairs}  # thesis: true (grids); original: false
  reachability: table                  # table | mlp (Section 4.3.3)
  reachability_capacity: 100000
  visited_goals: ${env.visited_goals}  # Section 4.3.4
  penalty: null                        # -(Hh + 1); original: -Hh
  test_retry: ${env.test_retry}        # not_allowed (thesis, author) | penalised | direct
her:
  enabled: true
  strategy: future
  n_relabel: 1
