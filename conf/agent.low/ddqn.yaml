# DDQN low agent / flat agent (thesis Table A.1), epsilon-greedy with the exploration schedule
algorithm: ddqn
gamma: ${env.gamma}
tau: 0.005
hidden: [128, 128, 128, 128]
lr: 3.0e-4
buffer_size: 500000
batch_size: 256
updates_per_episode: ${env.low_updates_per_episode}
