# Student distillation on this 2-core CPU (dsr.student.config.StudentConfig): the teacher's environment with 128
# instances (paper: 4096), 24 steps per iteration, 150 iterations (about 460k transitions). Table 7 GRUs.
profile: cpu_lb5
num_envs: 128
iterations: 150
num_steps_per_env: 24
save_interval: 25
seed: 0
threads: 2
torch_threads: 1
adaptation: {hidden_dim: 32, num_layers: 2, contact_threshold: 0.5, b_input: probability}
distill:
  num_learning_epochs: 4
  num_mini_batches: 4
  learning_rate: 1.0e-3
  max_grad_norm: 1.0
  lambda_imitate: 1.0
  lambda_dyna: 1.0
  lambda_b: 5.0
  lambda_f: 1.0
  beta_start: 0.5
  beta_iterations: 20
  train_actor: true
