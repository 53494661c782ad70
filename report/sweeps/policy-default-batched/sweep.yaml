controller: policy
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 28.382357835769653
  deterministic: 33.1114182472229
