controller: robust
world: default
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 36.77136588096619
  deterministic: 36.95321846008301
