# `cpu_nodr_prior` exploring at std 0.1: the watering can's teacher. At std 0.25 the can's training episodes
# succeed 0.1 of the time even while the actor is frozen at kinematic retargeting (which scores 0.26 with mean
# actions), PPO sees almost no success, and the teacher falls to 0.065; at 0.1 it stays at 0.29
# (docs/experiments.md, "One recipe over five tasks").
#   dsr rl train --task watering_can --profile cpu_nodr_prior_std01 --bank BANK --threads 1
base: cpu_nodr_prior
profile: cpu_nodr_prior_std01
network: {init_noise_std: 0.1}
