controller: geometric
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 105.27290534973145
