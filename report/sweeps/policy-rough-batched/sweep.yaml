controller: policy
world: rough
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 44.62667155265808
  deterministic: 51.60490155220032
