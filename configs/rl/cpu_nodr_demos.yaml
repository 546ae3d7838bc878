# Stage 1 of the held-out bowl recipe (docs/rl.md): `cpu_nodr` on the 7 scripted demonstrations for 1000
# iterations, from an action noise std of 0.5 (Table 5: 1.0; 0.5 learned on more seeds).
#   dsr rl train --task bowl --profile cpu_nodr_demos
base: cpu_nodr
profile: cpu_nodr_demos
iterations: 1000
network: {init_noise_std: 0.5}
references: {source: data}
