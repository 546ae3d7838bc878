# Student distillation as in the paper (App. C): 4096 environments, Table 7 GRUs (hidden 32, 2 layers), on a GPU
# machine. The paper gives neither the iteration count nor the loss weights: 1000 iterations, lambdas 1.
profile: paper
num_envs: 4096
iterations: 1000
num_steps_per_env: 24
save_interval: 100
seed: 0
threads: 16
torch_threads: 8
device: cuda
adaptation: {hidden_dim: 32, num_layers: 2, contact_threshold: 0.5, b_input: probability}
distill:
  num_learning_epochs: 4
  num_mini_batches: 8
  learning_rate: 1.0e-3
  max_grad_norm: 1.0
  lambda_imitate: 1.0
  lambda_dyna: 1.0
  lambda_b: 1.0
  lambda_f: 1.0
  beta_start: 0.5
  beta_iterations: 100
  train_actor: true
