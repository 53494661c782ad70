controller: policy
world: default
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 69.91918158531189
  deterministic: 74.50699043273926
