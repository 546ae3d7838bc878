# Batched simulation environment (dsr.sim.config.SimConfig). Every key is optional; unknown keys are rejected.
# Defaults: Table 6 (task-space residual action), Table 9 (domain randomization), 20 Hz policy / 120 Hz physics.
# contact: dsr.sim.scene.ContactSettings fields (empty: the contact study's chosen settings).
task: bottle
num_envs: 64
seed: 0
max_episode_steps: 0
physics: {policy_dt: 0.05, substeps: 6, nthread: 1, max_qvel: 1000.0, ik_max_iterations: 20,
  object_drop_height: -0.1}
action:
  representation: task_residual
  alpha: 0.8
  wrist_pos_scale: 0.02
  wrist_rot_scale_deg: 5.0
  fingertip_scale: 0.03
  wrist_pos_limit: 0.1
  wrist_rot_limit_deg: 40.0
  fingertip_limit: 0.05
  joint_scale: 0.5
  joint_residual_limit: 0.3
  task_wrist_pos_scale: 0.5
  task_wrist_rot_scale: 2.0
  task_fingertip_scale: 0.5
  workspace_low: [-0.3, -0.7, 0.0]
  workspace_high: [0.9, 0.7, 0.9]
  fingertip_box: 0.25
# contact_reading: b and f (and the contact rewards) from the mean force over the policy step's substeps, or
# "last" (its last substep only, which samples the contacts' chatter; docs/sim_env.md)
observation: {history: 30, force_scale: 10.0, contact_threshold: 0.05, contact_reading: mean}
# re-query of the reference when the object moves before the grasp, and a push to probe it (docs/sim_env.md)
requery: {enabled: false, threshold_m: 0.02, threshold_deg: 15.0, lead_steps: 10, max_per_episode: 2,
  rest_tol_m: 0.005, rest_tol_deg: 5.0}
push: {distance_m: 0.0, step: 10}
randomization:
  enabled: true
  restitution_via_damping: true
  contact_combine: mujoco  # or average (PhysX-style pair means; docs/sim_env.md)
  restitution_contacts: object_desk  # or all (the hand's contacts too; docs/sim_env.md)
  intrinsics_friction: object  # or hand_contact (e reports the hand-object contact's friction; docs/sim_env.md)
  rest_symmetric_objects: true  # a lying can starts with its drawn COM below its axis, at rest (docs/sim_env.md)
  robot_mass_scale: [0.5, 1.5]
  robot_static_friction: [0.2, 1.0]
  robot_dynamic_friction: [0.2, 1.0]
  robot_restitution: [0.0, 0.4]
  joint_stiffness_scale: [0.5, 1.5]
  joint_damping_scale: [0.3, 3.0]
  joint_limit_scale: [0.95, 1.05]
  joint_friction_scale: [0.8, 1.2]
  armature_scale: [0.8, 1.2]
  object_mass: [0.1, 1.0]
  object_static_friction: [0.2, 0.6]
  object_dynamic_friction: [0.2, 0.6]
  object_restitution: [0.0, 0.4]
  object_com_offset: [-0.02, 0.02]
  object_scale: [0.95, 1.05]
  desk_static_friction: [0.5, 1.1]
  desk_dynamic_friction: [0.5, 1.1]
  desk_restitution: [0.0, 0.4]
  gravity_z_offset: [0.0, 0.5]
contact: {}
