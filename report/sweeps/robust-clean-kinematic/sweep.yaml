controller: robust
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 23.830183506011963
  deterministic: 23.75699734687805
