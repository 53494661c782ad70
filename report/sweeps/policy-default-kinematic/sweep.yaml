controller: policy
world: default
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 57.51549935340881
  deterministic: 37.29547429084778
