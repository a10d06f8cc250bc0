# Simple MiniGrid Empty (thesis Section 5.1.1; learning parameters of Table A.3)
name: minigrid_empty
size: 15
max_steps: null        # 8 * size
num_envs: 64           # parallel training episodes B (thesis: 1); as good per episode as 16 (docs/results.md)
episodes: 5000
gamma: 1.0
low_horizon: 4         # Hl
high_horizon: 15       # Hh
run_limit: forward     # the author's MiniGrid rule: Hl forward moves within 2 Hl actions
visited_goals: false   # every cell of Empty is a valid goal
