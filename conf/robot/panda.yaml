# Franka Panda joint trajectory from the run's plan.npz (experiments/panda.py, docs/robot.md).
name: panda
enabled: true
plan_file: plan.npz            # relative to the run dir
table:                         # sim -> robot: p_robot = scale * Rz(yaw) R_yup_to_zup p_sim + centre
  centre_m: [0.5, 0.0, 0.0]    # object centre on the table, robot base frame (z up), metres
  yaw_rad: 0.0
  object_size_m: 0.30          # largest x-z side of rest_q after scaling (paper's real demo: 30 cm)
  scale: null                  # explicit scale; overrides object_size_m
grasp:
  approach_height_m: 0.10      # above the grasp point
  retreat_height_m: 0.10       # above the release point
  grasp_height_offset_m: 0.0   # TCP above the particle when grasping
  min_tcp_height_m: 0.005      # no TCP target below table + this
  gripper_yaw_rad: 0.0         # gripper points down, turned by this about z
  gripper_dwell_s: 0.5         # time to close / open the gripper
  home_q: null                 # start and end pose; null = Franka ready pose
ik:
  chunk_size: 128
  max_iterations: 200
  min_iterations: 3
  pos_tolerance_m: 1.0e-4
  rot_tolerance_rad: 1.0e-3
  damping: 1.0e-3
  max_pos_step_m: 0.05
  max_rot_step_rad: 0.2
  nullspace_gain: 0.2
  nullspace_tolerance_rad: 1.0e-4
  limit_margin_rad: 0.01
  device: cpu
  torch_threads: 1             # CPU threads during IK; null = torch default
trajectory:
  max_cartesian_step_m: 0.005
  max_joint_step_rad: 0.1
  max_refinements: 8
  velocity_scale: 0.5          # fraction of Franka's joint velocity limits
  acceleration_scale: 0.3      # fraction of Franka's joint acceleration limits
