controller: policy
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 42.66044998168945
  deterministic: 51.02802801132202
