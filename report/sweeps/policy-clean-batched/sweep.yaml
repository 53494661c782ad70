controller: policy
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 33.46489930152893
  deterministic: 35.140053033828735
