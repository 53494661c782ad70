controller: policy
world: default
engine: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 223.422917842865
