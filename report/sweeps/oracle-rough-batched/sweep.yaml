controller: oracle
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 311.7767264842987
