controller: policy
world: clean
physics: kinematic
trials: 15
length: 100.0
seed: 0
seconds:
  sampled: 19.611005067825317
  deterministic: 21.509708881378174
