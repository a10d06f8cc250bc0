# SAC low agent / flat agent for continuous actions (thesis Table A.4)
algorithm: sac
gamma: ${env.gamma}
fixed_alpha: ${env.sac_fixed_alpha}
updates_per_episode: ${env.low_updates_per_episode}
