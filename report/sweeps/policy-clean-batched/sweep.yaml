controller: policy
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 19.315542221069336
  deterministic: 23.656662940979004
