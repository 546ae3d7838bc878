# App. A augmentation with d in +/-5 cm (App. A: +/-20 cm), so that the augmented initial poses stay in the
# bowl's initial region; the references of the held-out bowl recipe (docs/rl.md).
# dsr data augment --task bowl --num-per-task 300 --seed 0 --profile augment_5cm
base: cpu
augment: {d_range_m: 0.05}
