# DDQN low agent / flat agent (thesis Table A.1), epsilon-greedy with the exploration schedule
algorithm: ddqn
gamma: ${env.gamma}
updates_per_episode: ${env.low_updates_per_episode}
