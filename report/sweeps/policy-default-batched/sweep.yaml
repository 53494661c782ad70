controller: policy
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 60.105982303619385
  deterministic: 52.98570513725281
