controller: oracle
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 339.7814917564392
