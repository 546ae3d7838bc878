# The paper's simulation numbers (paper/dexsynrefine.tex), for `dsr reproduce` to print beside ours.
# Each block names its source. "Pringles" in the paper is our task `bottle`. SR in %, OTE in m, OOE in deg.
table1_left:
  source: "Table 1 (left): first-frame wrist error under the initial-pose sweep, averaged over 5 tasks (mean, std)"
  mmfp: {pos: [0.015, 0.010], rot: [2.50, 1.71]}
  ditfull: {pos: [0.018, 0.010], rot: [2.65, 1.54]}
  tcvae: {pos: [0.121, 0.068], rot: [12.88, 11.02]}
jerk:
  source: "Sec. 4.1, 'Trajectory Smoothness': wrist jerk, translational m/s^3 and rotational rad/s^3 (mean, std)"
  mmfp: {trans: [29.83, 4.78], rot: [101.08, 17.12]}
  tcvae: {trans: [37.00, 8.52], rot: [139.14, 45.21]}
  ditfull: {trans: [41.03, 8.23], rot: [189.52, 33.82]}
table1_right:
  source: "Table 1 (right): downstream task-space residual RL on Pick Up and Hammer (mean, std)"
  task: hammer
  mmfp: {sr: [60.30, 3.04], ote: [0.053, 0.003], ooe: [50.00, 1.39]}
  ditfull: {sr: [49.10, 4.12], ote: [0.061, 0.010], ooe: [55.42, 2.54]}
table2:
  source: "Table 2: action representations on five tasks (SR, OTE, OOE)"
  kinematic_retargeting: {bottle: [5.8, 0.120, 88.8], watering_can: [0.0, 0.300, 65.1], bowl: [2.2, 0.147, 20.0], hammer: [0.0, 0.190, 101.8], book: [0.0, 0.283, 64.8]}
  joint_absolute: {bottle: [1.4, 0.119, 39.1], watering_can: [4.1, 0.130, 40.9], bowl: [89.0, 0.032, 10.8], hammer: [13.0, 0.151, 87.9], book: [64.4, 0.035, 20.0]}
  joint_residual: {bottle: [51.4, 0.071, 43.4], watering_can: [43.9, 0.113, 27.5], bowl: [7.1, 0.092, 24.3], hammer: [1.0, 0.169, 84.7], book: [41.5, 0.081, 30.5]}
  task_absolute: {bottle: [0.0, 0.134, 78.5], watering_can: [0.0, 0.132, 51.0], bowl: [23.1, 0.143, 28.4], hammer: [18.0, 0.131, 65.1], book: [0.5, 0.144, 41.9]}
  object_centric: {bottle: [66.4, 0.050, 33.3], watering_can: [19.5, 0.155, 50.3], bowl: [57.7, 0.055, 21.1], hammer: [52.7, 0.083, 55.4], book: [60.4, 0.045, 23.8]}
  task_residual: {bottle: [71.5, 0.044, 26.5], watering_can: [52.4, 0.107, 34.2], bowl: [94.8, 0.023, 6.8], hammer: [60.3, 0.053, 50.0], book: [61.6, 0.054, 24.7]}
table3:
  source: "Table 3: adaptation ablation on Hammer and Watering Can (SR, OTE, OOE)"
  teacher:
    full: {hammer: [60.3, 0.053, 50.0], watering_can: [52.4, 0.107, 34.2]}
    no_contact: {hammer: [23.4, 0.152, 87.2], watering_can: [0.1, 0.243, 72.2]}
    no_dynamics: {hammer: [9.3, 0.168, 97.0], watering_can: [5.6, 0.219, 67.0]}
  student:
    full: {hammer: [44.3, 0.068, 54.7], watering_can: [51.8, 0.111, 36.4]}
    no_contact: {hammer: [17.2, 0.163, 92.5], watering_can: [0.0, 0.228, 73.4]}
    no_dynamics: {hammer: [7.5, 0.175, 103.6], watering_can: [4.4, 0.223, 67.8]}
