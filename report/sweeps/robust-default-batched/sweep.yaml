controller: robust
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 32.69762396812439
  deterministic: 32.87444281578064
