controller: policy
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 62.575541257858276
  deterministic: 69.44173455238342
