controller: geometric
world: default
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 141.3254895210266
