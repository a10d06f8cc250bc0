# DDPG goal proposer (thesis Section 5.2)
# With this deterministic proposer also set lrgp.one_run_pairs=false: the thesis's one-run pairs lead it to
# propose the goal itself (Empty 15x15: AUC 0.30-0.36 with them, 0.84-0.88 without; docs/results.md)
algorithm: ddpg
buffer_size: 1000000
updates_per_episode: ${env.high_updates_per_episode}
