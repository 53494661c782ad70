controller: policy
world: default
physics: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 793.2081418037415
