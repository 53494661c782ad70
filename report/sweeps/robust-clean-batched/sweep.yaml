controller: robust
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 23.502145051956177
  deterministic: 23.463383197784424
