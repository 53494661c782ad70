controller: policy
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 54.1118483543396
  deterministic: 59.255062103271484
