controller: oracle
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 289.25338983535767
