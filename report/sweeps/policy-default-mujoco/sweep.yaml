controller: policy
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 552.9618880748749
