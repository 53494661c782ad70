controller: robust
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 88.37636995315552
  deterministic: 68.088707447052
