preset: no-downsampling
seed: 0
device: cpu
iterations: 25
world: default
field:
  amplitude: 0.2
  frequency: 1.8
env:
  num_envs: 256
  history: 3
  observation: points
  episode_time: 20.0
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
actor:
  hidden_dims:
  - 512
  - 256
  - 128
  activation: elu
  init_std: 1.0
  min_std: 0.0
critic:
  hidden_dims:
  - 512
  - 256
  - 128
  activation: elu
  observation: policy
eval:
  interval: 10
  trials: 8
  length: 30.0
final_eval:
  trials: 15
  length: 100.0
save_interval: 50
snapshot_interval: 0
torch_threads: 2
