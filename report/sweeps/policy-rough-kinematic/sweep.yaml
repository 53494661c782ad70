controller: policy
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 74.64846158027649
  deterministic: 158.74149918556213
