controller: oracle
world: default
physics: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 700.9071259498596
