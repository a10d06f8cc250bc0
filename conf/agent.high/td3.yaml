# TD3 goal proposer (thesis Section 5.2)
# With this deterministic proposer also set lrgp.one_run_pairs=false: the thesis's one-run pairs lead it to
# propose the goal itself (Empty 15x15: AUC 0.30-0.36 with them, 0.84-0.88 without; docs/results.md)
algorithm: td3
gamma: 1.0  # the high hierarchy's gamma (Section 4.3.2), whatever the env's; only the Bellman estimator reads it
tau: 0.005
hidden: [128, 128, 128, 128]
lr: 3.0e-4
buffer_size: 1000000
batch_size: 256
updates_per_episode: ${env.high_updates_per_episode}
