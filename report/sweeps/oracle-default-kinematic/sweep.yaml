controller: oracle
world: default
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 325.42211651802063
