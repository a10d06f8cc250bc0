# DDQN goal proposer (thesis Section 5.2: one Q-value per goal cell)
algorithm: ddqn
gamma: 1.0  # the high hierarchy's gamma (Section 4.3.2), whatever the env's; only the Bellman estimator reads it
tau: 0.005
hidden: [128, 128, 128, 128]
lr: 3.0e-4
buffer_size: 1000000
batch_size: 256
updates_per_episode: ${env.high_updates_per_episode}
