controller: oracle
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 268.76789450645447
