# `cpu_nodr_prior` exploring at std 0.1: the watering can's teacher. At std 0.25 the can's training episodes
# rarely succeed, and its teacher ends further below kinematic retargeting (0.425 against 0.565 on held-out
# references) than at 0.1 (0.485 on the same seed, 0.39-0.50 over three; docs/experiments.md, "Planned grasps
# for the bowl and the watering can").
#   dsr rl train --task watering_can --profile cpu_nodr_prior_std01 --bank BANK --threads 1
base: cpu_nodr_prior
profile: cpu_nodr_prior_std01
network: {init_noise_std: 0.1}
