controller: oracle
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 271.0976474285126
