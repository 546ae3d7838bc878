# A few seconds of distillation for tests and smoke runs: 4 environments, 8 steps per iteration, 2 iterations.
profile: tiny
num_envs: 4
iterations: 2
num_steps_per_env: 8
save_interval: 1
seed: 0
threads: 1
adaptation: {hidden_dim: 32, num_layers: 2}
distill: {num_learning_epochs: 2, num_mini_batches: 2, beta_start: 0.5, beta_iterations: 2}
