controller: geometric
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 121.3056001663208
