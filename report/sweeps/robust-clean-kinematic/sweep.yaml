controller: robust
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 22.217811346054077
  deterministic: 22.19298028945923
