# `cpu_nodr_zero` with a 50-iteration critic warm-up (actor and std frozen) and exploration std 0.25: updates from a
# random critic pull a zeroed actor off retargeting (bottle: 95.5 % -> 64 % on test_s0 after one update; docs/rl.md,
# docs/experiments.md "Teachers: checkpoint selection and the falling return").
#   dsr rl train --task bottle --profile cpu_nodr_zero_warm --data BOTTLE_SET/augmented --iterations 300
base: cpu_nodr_zero
profile: cpu_nodr_zero_warm
network: {init_noise_std: 0.25}
critic_warmup_iterations: 50
