controller: policy
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 23.990509271621704
  deterministic: 29.70331072807312
