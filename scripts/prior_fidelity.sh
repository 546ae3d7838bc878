#!/usr/bin/env bash
# Regenerates the prior fidelity report of docs/prior.md (docs/prior_fidelity/): the training data and a fresh
# held-out set from the same demonstrations, then `dsr prior fidelity` on a prior checkpoint.
#
#   bash scripts/prior_fidelity.sh OUT                 # the shipped prior (python/dsr/assets/prior_mmfp.pt)
#   bash scripts/prior_fidelity.sh OUT --train         # retrain all three priors (cpu profile, about 30 min on 2
#                                                      # cores, HOI-MMFP beside TC-VAE + DiT-Full) and report on
#                                                      # HOI-MMFP with the other two as baselines
#
# The feasibility section's teachers are the shipped ones (python/dsr/assets, their commands in its manifest).
#
# The data commands are deterministic in their seeds: demonstrations seed 0; training augmentation seed 0 (300 per
# task), held-out augmentation seed 1 (200 per task), and the held-out set's noise-free twin (data profile
# noise_free: the same draws without the keypoints' sensor noise).
set -euo pipefail
OUT=${1:?usage: prior_fidelity.sh OUT [--train]}
MODE=${2:-}
mkdir -p "$OUT"
if [ ! -d "$OUT/data/augmented" ]; then
  dsr data demos --out "$OUT/data" --seed 0
  dsr data augment --out "$OUT/data" --seed 0
fi
if [ ! -d "$OUT/heldout/augmented" ]; then
  mkdir -p "$OUT/heldout"
  cp -r "$OUT/data/demos" "$OUT/heldout/demos"
  dsr data augment --out "$OUT/heldout" --seed 1 --num-per-task 200
fi
if [ ! -d "$OUT/heldout_clean/augmented" ]; then
  # the held-out data's noise-free twin (the same draws, the keypoints without their sensor noise)
  dsr data demos --out "$OUT/heldout_clean" --seed 0 --profile noise_free
  dsr data augment --out "$OUT/heldout_clean" --seed 1 --num-per-task 200 --profile noise_free
fi
if [ "$MODE" = "--train" ]; then
  # two processes of one thread each: HOI-MMFP on one core, TC-VAE then DiT-Full on the other
  dsr prior train --data "$OUT/data" --out "$OUT/prior" --profile cpu --methods mmfp --threads 1 --no-progress \
    > "$OUT/train_mmfp.log" 2>&1 &
  dsr prior train --data "$OUT/data" --out "$OUT/prior" --profile cpu --methods tcvae,ditfull --threads 1 \
    --no-progress > "$OUT/train_baselines.log" 2>&1
  wait
  CKPT="$OUT/prior/mmfp/checkpoint.pt"
  BASELINES=(--baselines "$OUT/prior/tcvae/checkpoint.pt" "$OUT/prior/ditfull/checkpoint.pt")
else
  CKPT=$(python -c "from dsr.assets import find; print(find('prior'))")
  BASELINES=()
fi
dsr prior fidelity "$CKPT" --data "$OUT/heldout" --train-data "$OUT/data" --clean-data "$OUT/heldout_clean" \
  --out "$OUT/fidelity" "${BASELINES[@]}"
