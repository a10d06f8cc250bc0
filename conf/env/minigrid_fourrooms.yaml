# Simple MiniGrid FourRooms (thesis Section 5.1.1; Table A.3; 25,000 episodes in the thesis)
name: minigrid_fourrooms
size: 15
max_steps: null        # 8 * size
num_envs: 64           # parallel training episodes B (thesis: 1); as good per episode as 16 (docs/results.md)
episodes: 25000
gamma: 1.0
low_horizon: 4
high_horizon: 15
run_limit: forward
visited_goals: true    # walls are goals that can never be reached (Section 4.3.4)
