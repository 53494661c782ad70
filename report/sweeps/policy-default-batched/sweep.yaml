controller: policy
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 23.242462635040283
  deterministic: 24.919163942337036
