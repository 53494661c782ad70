controller: robust
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 189.56134271621704
