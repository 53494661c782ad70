controller: robust
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 217.94624733924866
