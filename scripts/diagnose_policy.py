"""Where a robust policy fails, measured two ways: a diagnostic, not a test.

    python scripts/diagnose_policy.py POLICY [--trials 96] [--seed 777] [--frequency LO HI] [--amplitude LO HI]

1. **Validation by field shape:** `trials` trials of 30 m drawn from the `robust` world (the training
   distribution; seed 777, not the runs' selection seed 12345), mean actions, successes binned by row
   spacing and by peak curvature A f^2 of the field drawn, and the oracle's successes on the same
   draws. `--frequency` and `--amplitude` replace the
   world's geometry ranges (session 5's robust world drew f 0-3 and A 0-0.3: `--frequency 0 3
   --amplitude 0 0.3`).
2. **Steering on static scans:** the robot on straight `default` rows of 0.60 to 0.90 m, heading
   0 and 0.2 rad (11 deg) off the row, at lateral offsets -0.2 to 0.2 m, its history filled with that one
   scan; the yaw rate the policy commands at each offset (mean over 8 places along the row). A policy
   that reads rows of every spacing alike commands alike at the same offset and heading.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np
import torch
from tensordict import TensorDict

from croprl.controllers import make_controller
from croprl.evaluate.protocol import evaluate
from croprl.policy.controller import load_policy
from croprl.policy_io import omega_of_action
from croprl.sim import field as F
from croprl.sim.perception import Perception
from croprl.world import load_world

OFFSETS = np.linspace(-0.2, 0.2, 9)  # m
SPACINGS = (0.6, 0.7, 0.8, 0.9)  # m
PLACES = 8  # along the row, averaged


def validation_by_shape(policy, trials: int, seed: int, geometry: dict) -> None:
    world = load_world("robust")
    world = replace(world, field=replace(world.field, **geometry))
    out = evaluate(policy.controller(sampled=False), world, trials=trials, length=30.0, seed=seed, record=True)
    ok, params = out["trials"]["success"].astype(bool), out["params"]
    peak = params[:, F.AMPLITUDE] * params[:, F.FREQUENCY] ** 2
    shape = f"f {world.field.frequency}, A {world.field.amplitude}"
    print(f"validation: {ok.sum()}/{trials} trials of 30 m in the robust world (seed {seed}; {shape}), mean actions")
    for name, values, edges in (("row spacing (m)", params[:, F.ROW_SPACING], (0.55, 0.65, 0.75, 0.82, 0.91)),
                                ("peak curvature (1/m)", peak, (0.0, 0.3, 0.7, 1.0, 1.41))):
        bins = np.digitize(values, edges) - 1
        cells = [f"[{edges[b]:.2f}, {edges[b + 1]:.2f}): {ok[bins == b].sum()}/{(bins == b).sum()}"
                 for b in range(len(edges) - 1)]
        print(f"  by {name}: " + ", ".join(cells))
    # the same draws for the privileged planner: what the robot itself can drive
    oracle = evaluate(make_controller("oracle", world), world, trials=trials, length=30.0, seed=seed)
    print(f"  the oracle on the same draws: {int(oracle['trials']['success'].sum())}/{trials}")


def steering_on_static_scans(policy) -> None:
    world = load_world("default")
    # what the policy's own robot turns at per unit action: the one it was trained on, not the default world's
    omega_max = policy.world.robot.nominal().omega_max
    inputs = policy.inputs
    print("steering on static scans of straight rows: commanded yaw rate (rad/s) at lateral offset (m)")
    print("  offset              " + " ".join(f"{y:+.2f}" for y in OFFSETS))
    for heading in (0.0, 0.2):
        for spacing in SPACINGS:
            rows = replace(world.field, row_spacing=spacing, amplitude=0.0, frequency=0.0)
            n = len(OFFSETS) * PLACES
            g = torch.Generator().manual_seed(0)
            params, seeds = F.sample_params([rows], torch.arange(n), g), F.sample_seeds([rows], torch.arange(n), g)
            poses = torch.tensor([[10.0 + 3.0 * (k // len(OFFSETS)), OFFSETS[k % len(OFFSETS)], heading]
                                  for k in range(n)], dtype=torch.float64)
            # the policy's own frames and row map (its preprocessing), in the default world's fields and sensor
            perception = Perception(replace(world, field=rows, row_map=inputs.row_map), n, inputs.observation,
                                    inputs.history, seed=0)
            perception.begin(params, seeds, poses)
            # a policy that reads its last action is probed as at an episode's start: it was 0
            obs = TensorDict({"policy": inputs.actor_input(perception.history.frames.float(), torch.zeros(n))},
                             batch_size=[n])
            with torch.inference_mode():
                action = policy.actor(obs).squeeze(1).numpy().reshape(PLACES, len(OFFSETS)).mean(0)
            omega = omega_of_action(action, omega_max)
            print(f"  heading {heading:.1f}, {spacing:.2f} m " + " ".join(f"{w:+.2f}" for w in omega))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--trials", type=int, default=96)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--frequency", type=float, nargs=2, metavar=("LO", "HI"), help="rad/m, the drawn f range")
    parser.add_argument("--amplitude", type=float, nargs=2, metavar=("LO", "HI"), help="m, the drawn A range")
    args = parser.parse_args(argv)
    geometry = {name: tuple(value) for name, value in (("frequency", args.frequency), ("amplitude", args.amplitude))
                if value is not None}
    policy = load_policy(args.policy)
    validation_by_shape(policy, args.trials, args.seed, geometry)
    steering_on_static_scans(policy)
    return 0


if __name__ == "__main__":
    sys.exit(main())
