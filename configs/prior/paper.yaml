# App. B as written: d_h 256, 3 layers, 4 heads, one token per frame, 1000 epochs, batch 256, AdamW 3e-4.
profile: paper
model:
  d_model: 256
  num_heads: 4
  num_layers: 3
  mlp_ratio: 4.0
  dropout: 0.1
  latent_dim: 16
  frame_patch: 1
train:
  epochs: 1000
  batch_size: 256
  lr: 3.0e-4
  weight_decay: 1.0e-4
  grad_clip: 1.0
  checkpoint_every: 10
sample:
  steps: 50
  solver: heun
