controller: robust
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 27.004655122756958
  deterministic: 25.579627752304077
