# @package _global_
# Learning Recursive Goal Proposal (thesis Chapter 4)
algorithm: lrgp
lrgp:
  low_horizon: ${env.low_horizon}      # Hl
  high_horizon: ${env.high_horizon}    # Hh
  run_limit: ${env.run_limit}          # actions | forward
  one_run_pairs: ${env.one_run_pairs}  # thesis: true (grids); original: false
  next_run_subgoals: ${env.next_run_subgoals}  # thesis: false (every hindsight subgoal i < k < j)
  visited_goals: ${env.visited_goals}  # Section 4.3.4
  test_retry: ${env.test_retry}        # not_allowed (thesis, author) | penalised | direct
