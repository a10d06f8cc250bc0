# SAC goal proposer (thesis Table A.2; continuous proposals floored into cells on grids)
algorithm: sac
fixed_alpha: ${env.sac_fixed_alpha}
buffer_size: 1000000
updates_per_episode: ${env.high_updates_per_episode}
