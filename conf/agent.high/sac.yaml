# SAC goal proposer (thesis Table A.2; continuous proposals floored into cells on grids)
algorithm: sac
gamma: 1.0  # the high hierarchy's gamma (Section 4.3.2), whatever the env's; only the Bellman estimator reads it
tau: 0.005
hidden: [128, 128, 128, 128]
lr: 3.0e-4
alpha: 1.0
fixed_alpha: ${env.sac_fixed_alpha}
buffer_size: 1000000
batch_size: 256
updates_per_episode: ${env.high_updates_per_episode}
