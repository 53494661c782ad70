controller: geometric
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 234.65472722053528
