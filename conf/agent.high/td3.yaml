# TD3 goal proposer (thesis Section 5.2)
defaults:
  - agent_schema
algorithm: td3
gamma: ${env.gamma}
tau: 0.005
hidden: [128, 128, 128, 128]
lr: 3.0e-4
buffer_size: 1000000
batch_size: 256
updates_per_episode: 5
