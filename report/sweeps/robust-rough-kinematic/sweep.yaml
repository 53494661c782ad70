controller: robust
world: rough
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 93.01115345954895
  deterministic: 90.94258832931519
