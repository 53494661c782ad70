controller: policy
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 32.86279249191284
  deterministic: 33.47443103790283
