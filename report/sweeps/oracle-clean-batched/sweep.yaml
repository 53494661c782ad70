controller: oracle
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 282.7841229438782
