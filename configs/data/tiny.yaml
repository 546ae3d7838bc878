# Data for tests and smoke runs (`dsr demo --retrain --profile tiny`, `dsr reproduce --profile tiny`): the `cpu`
# profile with 4 augmented trajectories per task (one shard each). The seven demonstrations per task stay: they
# take about a second for all five tasks. T stays 220, the length every prior profile expects.
base: cpu
augment: {num_per_task: 4}
