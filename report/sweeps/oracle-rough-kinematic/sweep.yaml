controller: oracle
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 333.9736557006836
