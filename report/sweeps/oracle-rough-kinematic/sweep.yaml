controller: oracle
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 349.6064381599426
