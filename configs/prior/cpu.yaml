# Reduced budget that trains all three methods on all five tasks (1500 trajectories) in under 30 minutes on a
# 2-core CPU. Changes against `paper` (everything else is App. B as written):
#   d_model 256 -> 96 (4 heads of 24), frame_patch 1 -> 5 (5 consecutive frames per sequence token: 44 tokens
#   instead of 220; the latent flow's 16 tokens are unchanged), epochs 1000 -> 30, batch 256 -> 64 (more steps
#   per epoch), lr 3e-4 -> 1e-3 (the short schedule), checkpoints every 5 epochs.
profile: cpu
model:
  d_model: 96
  num_heads: 4
  num_layers: 3
  mlp_ratio: 4.0
  dropout: 0.1
  latent_dim: 16
  frame_patch: 5
train:
  epochs: 30
  batch_size: 64
  lr: 1.0e-3
  weight_decay: 1.0e-4
  grad_clip: 1.0
  checkpoint_every: 5
tcvae:
  # tuned on validation by `dsr prior tune-tcvae` (alphas 0, 0.01, 0.05, 0.2, 1; 6-epoch sweep; docs/prior.md):
  # 0 scored best, within 1 % of 0.01-0.2 (one seed), 1.0 clearly worse.
  alpha: 0.0
sample:
  steps: 50
  solver: heun
