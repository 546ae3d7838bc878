# Seconds of training for tests and smoke runs (`dsr demo --retrain --profile tiny`, `dsr reproduce --profile
# tiny`): a one-layer 32-wide transformer, 2 epochs, 3 flow steps. Its samples are not meant to be good.
profile: tiny
model:
  d_model: 32
  num_heads: 4
  num_layers: 1
  frame_patch: 5
train:
  epochs: 2
  batch_size: 8
  checkpoint_every: 1
  val_fraction: 0.2
sample:
  steps: 3
