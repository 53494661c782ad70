controller: geometric
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 157.9781138896942
