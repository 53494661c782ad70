controller: geometric
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 101.86167216300964
