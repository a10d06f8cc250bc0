# SAC low agent / flat agent for continuous actions (thesis Table A.4)
algorithm: sac
gamma: ${env.gamma}
tau: 0.005
hidden: [128, 128, 128, 128]
lr: 3.0e-4
alpha: 1.0
fixed_alpha: ${env.sac_fixed_alpha}
buffer_size: 500000
batch_size: 256
updates_per_episode: ${env.low_updates_per_episode}
