# DDQN goal proposer (thesis Section 5.2: one Q-value per goal cell)
algorithm: ddqn
buffer_size: 1000000
updates_per_episode: ${env.high_updates_per_episode}
