controller: robust
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 25.877784490585327
  deterministic: 26.81774115562439
