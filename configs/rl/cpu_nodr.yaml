# `cpu` with domain randomization off: the shipped teachers' profile (docs/rl.md), and the setting of the
# measured Table 2 (docs/experiments.md, "Teachers: action representations (Table 2)").
base: cpu
profile: cpu_nodr
sim: {randomization: {enabled: false}}
