# Seconds of training for tests and smoke runs (`dsr demo --retrain --profile tiny`, `dsr reproduce --profile
# tiny`): the `cpu` architecture at toy sizes, 2 epochs, 3 flow steps. Its samples are not meant to be good.
profile: tiny
model:
  d_model: 32
  num_heads: 4
  num_layers: 1
  dropout: 0.0
  frame_patch: 5
  decoder: bspline
  control_points: 22
  backbone: mlp
  mlp_width: 64
  mlp_blocks: 1
  standardize_latent: true
train:
  epochs: 2
  batch_size: 8
  checkpoint_every: 1
  val_fraction: 0.2
sample:
  steps: 3
