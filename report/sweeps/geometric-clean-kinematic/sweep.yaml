controller: geometric
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 146.44909572601318
