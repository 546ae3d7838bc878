# The `cpu` data without the keypoints' sensor noise: the same demonstrations, poses, timing and augmentation
# draws (the noise is drawn and scaled by 0), so each trajectory is the noise-free twin of its `cpu` counterpart.
# The prior's reconstruction of the signal, without the noise, is measured against it (docs/experiments.md,
# "The autoencoder and the keypoints' noise").
#   dsr data demos --out CLEAN --profile noise_free && dsr data augment --out CLEAN --seed 1 --num-per-task 200
base: cpu
demos: {keypoint_noise_m: 0.0}
