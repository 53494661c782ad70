controller: robust
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 61.5043363571167
  deterministic: 60.23614740371704
