controller: geometric
world: default
physics: mujoco
trials: 15
length: 100.0
seed: 0
seconds:
  deterministic: 516.9183475971222
