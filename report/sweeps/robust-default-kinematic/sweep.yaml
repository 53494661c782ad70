controller: robust
world: default
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 59.04623556137085
  deterministic: 50.02380704879761
