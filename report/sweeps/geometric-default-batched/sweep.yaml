controller: geometric
world: default
engine: batched
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 107.78121733665466
