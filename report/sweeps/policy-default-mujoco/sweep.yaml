controller: policy
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 504.7344262599945
