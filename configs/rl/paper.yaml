# Teacher PPO as in the paper (App. C, Tables 5 and 7): 8192 environments, [1024, 512, 256, 128] ELU actor and
# critic, a [128, 64] ELU intrinsic encoder to a 16-d z_dyna, initial noise std 1.0. For a GPU machine.
profile: paper
num_envs: 8192
iterations: 5000
num_steps_per_env: 24
save_interval: 200
seed: 0
threads: 16
torch_threads: 8
device: cuda
device_kernels: warp  # the fused Warp kernel set: ~100 launches per policy step (docs/warp_backend.md)
network:
  actor_hidden_dims: [1024, 512, 256, 128]
  critic_hidden_dims: [1024, 512, 256, 128]
  encoder_hidden_dims: [128, 64]
  latent_dim: 16
  activation: elu
  init_noise_std: 1.0
references: {source: bank, bank_size: 8192}
