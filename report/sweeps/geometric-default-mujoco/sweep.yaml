controller: geometric
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 292.41763138771057
