# The profile that trains all three priors on all five tasks (1500 trajectories) in under 30 minutes on a 2-core
# CPU. Against `paper` (App. B as written):
#   - the AE / VAE encoder and decoder are residual MLPs (512 wide, 2 blocks each) over the trajectory's 44 cubic
#     B-spline control points, and the decoder's output is that spline: smooth by construction (docs/prior.md,
#     "Design of the cpu profile", gives the measurements behind each choice);
#   - the latent flow runs on z* standardized per coordinate;
#   - d_h 128 for the latent flow and DiT-Full, DiT-Full on 10-frame tokens (22 instead of 220);
#   - 200 epochs of batch 64 (4,600 steps) for TC-VAE and DiT-Full, lr 1e-3; HOI-MMFP's autoencoder trains for 360
#     epochs under a cosine schedule (at 200 it underfits, and the autoencoder is what sets the first frame and the
#     wrist error: docs/experiments.md), its latent flow for 300 under a cosine schedule (the annealed end is what
#     places the object inside the task's goal: task validity in docs/prior.md);
#   - position features whose spread is below 5 mm (ten times the keypoints' 0.5 mm sensor noise: keypoints rigid in
#     the wrist frame) are normalized as if they spread 5 mm, so that the models do not learn that noise magnified
#     to unit variance (docs/prior.md, "Normalization");
#   - no dropout (the data's 1,425 training trajectories are fitted, not memorized: see the memorization section
#     of `dsr prior fidelity`).
profile: cpu
model:
  d_model: 128
  num_heads: 4
  num_layers: 3
  mlp_ratio: 4.0
  dropout: 0.0
  latent_dim: 16
  frame_patch: 10
  decoder: bspline
  control_points: 44
  backbone: mlp
  mlp_width: 512
  mlp_blocks: 2
  standardize_latent: true
train:
  epochs: 200
  ae_epochs: 360
  batch_size: 64
  lr: 1.0e-3
  weight_decay: 1.0e-4
  grad_clip: 1.0
  ae_lr_schedule: cosine
  ae_warmup_epochs: 5
  ae_min_lr_ratio: 0.02
  flow_epochs: 300
  flow_lr_schedule: cosine
  flow_min_lr_ratio: 0.02
  checkpoint_every: 20
  position_std_floor_m: 0.005
tcvae:
  # chosen by `dsr prior tune-tcvae` on validation for the earlier Transformer architecture of this profile, not
  # re-tuned for the residual MLP (docs/prior.md)
  alpha: 0.0
sample:
  steps: 50
  solver: heun
