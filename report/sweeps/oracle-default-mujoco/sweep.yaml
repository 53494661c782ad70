controller: oracle
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 505.09236454963684
