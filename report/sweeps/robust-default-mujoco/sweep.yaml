controller: robust
world: default
physics: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 358.1556372642517
