controller: robust
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 60.08821892738342
  deterministic: 62.45503258705139
