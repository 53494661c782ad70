"""How a policy fails on a tight sinusoidal row: a diagnostic, not a test.

    python scripts/bend_anatomy.py POLICY [--frequency 2.6] [--amplitude 0.2] [--trials 30] [--seed 3]
                                          [--length 100] [--world default] [--mirror-average]

1. **Path:** successes on that field (mean actions, 100 m rows), and the path driven against the
   centre line's: its length per m of row (a path shorter than the centre line's cuts the bends), its
   RMS lateral offset, and how far inside the bend it is at the apexes (|curvature| above 80 % of its peak).
2. **Crashes:** for each trial that collides, the bend it collided in (the last apex passed: a left
   bend, where the row turns left, or a right one), how far past that apex (degrees of phase f x), its
   heading off the row's tangent, and the yaw rate it commanded over its last second against the yaw
   rate the centre line asks for there (speed x curvature).
3. **Plants and rows:** the same field with 0.15, 0.25 and 0.35 m plants and 0.60 to 0.90 m rows.
4. `--mirror-average`: parts 1 and 2 again for the actor averaged with its own mirror image,
   (a(o) - a(mirror o)) / 2 (`croprl.learn.symmetry.mirror_actor_input`): left and right bends then drive alike.

Every trial starts as SPEC.md's evaluation does; `--seed` draws the fields and starts.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np
import torch
from tensordict import TensorDict

from croprl.controllers import Controller
from croprl.evaluate.protocol import evaluate_fields
from croprl.learn.symmetry import mirror_actor_input
from croprl.policy.controller import load_policy
from croprl.policy_io import omega_of_action
from croprl.ranges import as_pair
from croprl.sim import field as F
from croprl.world import load_world


class MirrorAveraged(torch.nn.Module):
    """An actor averaged with its mirror image: odd in the row maps (and in the last action it reads)."""

    def __init__(self, actor, cells: tuple[int, int], last_command: bool):
        super().__init__()
        self.actor, self.cells, self.last_command = actor, cells, last_command

    def forward(self, obs):
        mirrored = mirror_actor_input(obs["policy"], self.cells, self.last_command)
        image = TensorDict({"policy": mirrored}, batch_size=obs.batch_size)
        return 0.5 * (self.actor(obs) - self.actor(image))


class Recording(Controller):
    """A controller that keeps every action it returns ((steps, trials) once stacked)."""

    def __init__(self, controller):
        self.controller, self.actions = controller, []
        self.inputs = controller.inputs  # what the policy reads, which the evaluation builds its env for

    def reset(self, num_envs, device):
        self.actions = []
        self.controller.reset(num_envs, device)

    def __call__(self, observation):
        actions = self.controller(observation)
        self.actions.append(actions.detach().reshape(-1).cpu().numpy().copy())
        return actions


def anatomy(policy, world, args) -> None:
    amplitude, frequency, trials = args.amplitude, args.frequency, args.trials
    field = replace(world.field, amplitude=amplitude, frequency=frequency)
    recording = Recording(policy.controller(sampled=False))
    result = evaluate_fields(recording, world, {"field": field}, trials, args.length, args.seed, record=True)["field"]
    poses = np.asarray(result["poses"])  # (steps, trials, 3), NaN once a trial ended
    actions = np.array(recording.actions)
    x, y, yaw = poses[..., 0], poses[..., 1], poses[..., 2]
    lateral = y - F.sinusoid_centre(amplitude, frequency, x)
    heading = yaw - np.arctan(F.sinusoid_slope(amplitude, frequency, x))
    curvature = F.sinusoid_curvature(amplitude, frequency, x)  # > 0: turning left
    alive = ~np.isnan(x)
    success = [bool(ok) for ok in result["trials"]["success"]]
    driven, along = result["trials"]["path_length"].sum(), result["trials"]["distance"].sum()
    u = np.linspace(0, 2 * np.pi, 10001)
    centre = np.sqrt(1 + (amplitude * frequency * np.cos(u)) ** 2).mean()
    apex = alive & (np.abs(curvature) > 0.8 * amplitude * frequency**2)
    inside = np.mean(lateral[apex] * np.sign(curvature[apex]))
    print(f"  {sum(success)}/{trials} x {args.length:g} m; path {driven / along:.4f} m per m of row (centre line "
          f"{centre:.4f}), RMS lateral {np.sqrt(np.nanmean(lateral**2)):.3f} m, {inside:+.3f} m inside the bend "
          "at the apexes")
    speed, omega_max = (float(np.mean(as_pair(getattr(world.robot, name)))) for name in ("speed", "omega_max"))
    sides = {"left": 0, "right": 0}
    last = alive.sum(0) - 1
    for trial in range(trials):
        if success[trial]:
            continue
        k = last[trial]
        phase = (frequency * x[k, trial]) % (2 * np.pi)
        # apexes: phase 90 deg turns right (y'' < 0), 270 deg turns left
        past_left, past_right = (phase - 1.5 * np.pi) % (2 * np.pi), (phase - 0.5 * np.pi) % (2 * np.pi)
        side, past = ("left", past_left) if past_left < past_right else ("right", past_right)
        sides[side] += 1
        window = slice(max(k - 10, 0), k + 1)
        commanded = omega_of_action(actions[window, trial], omega_max).mean()
        wanted = (speed * curvature[window, trial]).mean()
        print(f"    trial {trial:2d}: ended at x {x[k, trial]:6.2f} m, {np.degrees(past):3.0f} deg past a {side} apex, "
              f"{np.degrees(heading[k, trial]):+5.1f} deg off the tangent; last second commanded "
              f"{commanded:+.2f} rad/s where the row turns {wanted:+.2f}")
    print(f"  trials ended after a left apex {sides['left']}, after a right apex {sides['right']}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--frequency", type=float, default=2.6, help="rad/m")
    parser.add_argument("--amplitude", type=float, default=0.2, help="m")
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--length", type=float, default=100.0, help="m per row")
    parser.add_argument("--world", default="default")
    parser.add_argument("--mirror-average", action="store_true")
    args = parser.parse_args(argv)
    if args.amplitude <= 0 or args.frequency <= 0:
        parser.error("--frequency and --amplitude must be > 0: a straight row has no bends")
    policy = load_policy(args.policy)
    world = load_world(args.world)
    row_map = policy.inputs.row_map  # what the actor reads, whichever world it drives in
    if args.mirror_average and abs(row_map.y_min + row_map.y_length / 2) > 1e-9:
        parser.error("--mirror-average needs a row map centred on the sensor's x axis")
    print(f"{args.policy}: {world.name} world, f = {args.frequency:g} rad/m, A = {args.amplitude:g} m, "
          f"{args.trials} trials, seed {args.seed}, mean actions")
    print("1-2. path and collisions")
    anatomy(policy, world, args)
    print("3. plants and rows (successes)")
    base = replace(world.field, amplitude=args.amplitude, frequency=args.frequency)
    variants = {f"{p:.2f} m plants": replace(base, plant_spacing=p) for p in (0.15, 0.25, 0.35)}
    variants.update({f"{r:.2f} m rows": replace(base, row_spacing=r) for r in (0.6, 0.7, 0.8, 0.9)})
    results = evaluate_fields(policy.controller(sampled=False), world, variants, args.trials, args.length, args.seed)
    for name, r in results.items():
        print(f"  {name}: {sum(bool(ok) for ok in r['trials']['success'])}/{args.trials}")
    if args.mirror_average:
        cells = (row_map.cells_x, row_map.cells_y)
        averaged = load_policy(args.policy)
        averaged.actor = MirrorAveraged(averaged.actor, cells, averaged.inputs.last_command)
        print("4. mirror-averaged actor: path and collisions")
        anatomy(averaged, world, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
