controller: policy
world: clean
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 17.864388465881348
  deterministic: 18.805182456970215
