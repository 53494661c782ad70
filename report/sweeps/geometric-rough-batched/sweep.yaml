controller: geometric
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 141.12213158607483
