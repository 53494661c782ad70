preset: robust
seed: 0
device: cpu
iterations: 600
world:
  name: robust
  field:
    amplitude:
    - 0.1
    - 0.3
    frequency:
    - 1.5
    - 3.0
    row_spacing:
    - 0.55
    - 0.9
    plant_spacing:
    - 0.15
    - 0.35
    jitter:
    - 0.0
    - 0.04
    gap_prob:
    - 0.0
    - 0.2
    radius_min: 0.01
    radius_max: 0.02
    height_min:
    - 0.5
    - 1.0
    height_max:
    - 1.0
    - 2.2
    leaves_per_plant:
    - 0
    - 6
    leaf_height_min: 0.15
    leaf_height_max: 1.2
    leaf_reach_min: 0.1
    leaf_reach_max:
    - 0.2
    - 0.4
    leaf_droop_max: 0.15
    leaf_width_min: 0.02
    leaf_width_max:
    - 0.03
    - 0.07
    rows_per_side: 3
    row_length: 100.0
    seed: null
    max_curvature: 1.4
  robot:
    length: 0.54
    width: 0.32
    body_height: 0.35
    speed:
    - 0.5
    - 0.63
    omega_max: 1.2
    lag:
    - 0.05
    - 0.2
    yaw_gain:
    - 0.85
    - 1.0
    slip:
    - 0.0
    - 0.08
    control_dt: 0.1
    substeps: 5
  lidar:
    elevations_deg:
    - -15.0
    - -13.0
    - -11.0
    - -9.0
    - -7.0
    - -5.0
    - -3.0
    - -1.0
    - 1.0
    - 3.0
    - 5.0
    - 7.0
    - 9.0
    - 11.0
    - 13.0
    - 15.0
    rings:
    - 6
    - 7
    - 8
    - 9
    columns: 1800
    max_range: 100.0
    min_range: 0.0
    range_noise_std:
    - 0.0
    - 0.02
    dropout_prob:
    - 0.0
    - 0.05
    mount_x: 0.0
    mount_y: 0.0
    mount_height:
    - 0.35
    - 0.45
    mount_roll_deg:
    - -1.0
    - 1.0
    mount_pitch_deg:
    - -1.0
    - 1.0
  row_map:
    voxel_size: 0.1
    x_min: 0.0
    y_min: -1.5
    x_length: 3.0
    y_length: 3.0
    z_min: -0.2
    z_max: 0.2
    spacing_reference: 0.7
  reward:
    task_weight: 5.0
    progress: x
    smoothness_sigma: 0.5
    collision_penalty: 1.0
    centre_weight: 0.5
    action_bound_weight: 1.0
  episode:
    time_limit: 20.0
    start_margin: 1.0
    train_lateral: 0.1
    train_heading_deg: 10.0
    eval_lateral: 0.05
    eval_heading_deg: 5.0
    eval_time_factor: 2.0
  terrain:
    roll_deg:
    - 0.0
    - 2.0
    pitch_deg:
    - 0.0
    - 1.5
    wavelength_min: 1.5
    wavelength_max: 8.0
    waves: 4
  leaves_collide: false
env:
  num_envs: 256
  history: 3
  observation: row_map
  last_command: false
num_steps_per_env: 24
algorithm:
  class_name: PPO
  clip_param: 0.2
  learning_rate: 0.001
  gamma: 0.99
  lam: 0.95
  schedule: adaptive
  desired_kl: 0.01
  entropy_coef: 0.005
  value_loss_coef: 1.0
  num_learning_epochs: 5
  num_mini_batches: 4
  max_grad_norm: 1.0
  use_clipped_value_loss: true
  use_mixed_precision: false
  symmetry_cfg: null
actor:
  hidden_dims:
  - 256
  - 128
  activation: elu
  init_std: 0.6
  min_std: 0.1
critic:
  hidden_dims:
  - 256
  - 128
  activation: elu
  observation: privileged
eval:
  interval: 25
  trials: 24
  length: 30.0
final_eval:
  trials: 15
  length: 100.0
save_interval: 50
checkpoint_seconds: 120.0
snapshot_interval: 50
torch_threads: 2
curriculum:
  start: default
  widen_until: 0.55
  hold:
  - field.row_spacing
