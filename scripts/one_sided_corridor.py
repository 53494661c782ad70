"""What the policies do where the corridor has plants on one side only, and what the robot's check says.

    PYTHONPATH=src .venv/bin/python scripts/one_sided_corridor.py [--envs 64] [--steps 150]

Closed loop in the simulator (kinematic physics, mean actions, each policy's own row map), 15 s from the
row's start, with the visible row on the left in half the environments and on the right in the other
half (`toward` is signed so that positive turns, or moves, toward the visible row):

- `corridor`: the evaluation start between two rows (the reference);
- `outer lane`: the field's outermost lane, plants on one side only (one row per side, the robot one
  row spacing off their centre): the neighbour row and the one beyond it on one side, nothing on the other;
- `missing row`: one neighbour row missing all along, the row beyond it 1.5 row spacings away (rows
  twice the spacing apart, the robot a quarter of that off their centre; its row maps drawn at the
  field's spacing, as the robot is told it).

Fields: the default world (Table 3's, where both policies are reported) on the straight row, the
training field and Table 3's tightest bend; the policy's own training world (the robust policy's is
`croprl.world.make_world("robust")`: its sparse plants, gaps, spacings, robots and rough ground); and a
field sparser than any training (gap_prob 0.25, plant_spacing 0.35 m, rows 0.9 m apart); then, for many
more scans, the robust policy between the rows of `--draws` of its world's draws. Every scan those
drives read goes through `croprl.deploy.corridor`'s check as `RowFollower` applies it (after
`min_occupied_cells`): on the corridors, every stop is a false one.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import torch
from tensordict import TensorDict

from croprl.deploy.corridor import CorridorBounds, CorridorCheck
from croprl.deploy.watchdog import WatchdogConfig
from croprl.policy.controller import load_policy
from croprl.policy_io import FrameHistory
from croprl.rowmap import row_map
from croprl.sim import field as F
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.world import make_world

POLICIES = ("report/policy.pt", "report/policy_robust.pt")
SCENARIOS = ("corridor", "outer lane", "missing row")
FIELDS = {  # name: (world, field overrides); None: the policy's own training world
    "straight": ("default", {"amplitude": 0.0}),
    "f=1.8, A=0.2": ("default", {"amplitude": 0.2, "frequency": 1.8}),
    "f=2.6, A=0.2": ("default", {"amplitude": 0.2, "frequency": 2.6}),
    "own world": (None, {}),
    "sparse": ("default", {"gap_prob": 0.25, "plant_spacing": 0.35, "row_spacing": 0.9}),
}


def _scaled(value, factor: float):
    return tuple(factor * v for v in value) if isinstance(value, tuple | list) else factor * value


def drive(loaded, world, scenario: str, envs: int, steps: int, seed: int) -> dict:
    """One closed-loop batch in `world` (its field the scenario's): per step the row maps the policy
    read, ω, and who was still driving."""
    overrides = {}
    spread = 2.0 if scenario == "missing row" else 1.0  # rows `spread` field spacings apart
    if scenario == "outer lane":
        overrides["rows_per_side"] = 1
    if scenario == "missing row":
        overrides.update(rows_per_side=2, row_spacing=_scaled(world.field.row_spacing, spread))
    inputs = loaded.inputs  # its frames and row map, whichever world it drives in
    world = replace(world, field=replace(world.field, **overrides), row_map=inputs.row_map)
    env = CropRowEnv(EnvConfig(num_envs=envs, world=world, inputs=inputs, mode="eval", expose_points=True, seed=seed))
    spacing = env.params[:, F.ROW_SPACING] / spread  # the field's row spacing: what the robot is told
    side = torch.where(torch.arange(envs) % 2 == 0, 1.0, -1.0).double()  # +1: the visible row on the left
    shift = {"corridor": 0.0, "outer lane": -1.0, "missing row": 0.25}[scenario]  # x the rows' spacing
    with torch.inference_mode():
        pose = env.pose.clone()
        pose[:, 1] += side * shift * env.params[:, F.ROW_SPACING]
        env.physics.place(torch.arange(envs), pose, env.robots)
        env.perception.begin(env.params, env.seeds, env.pose, env.attitude())
    controller = loaded.controller(sampled=False)
    controller.reset(envs, env.device)
    history, maps, omega, active, lateral = None, [], [], [], []
    for _ in range(steps):
        running = ~env.finished.clone()
        frame = row_map(env.last_points.numpy(), inputs.row_map, spacing.numpy())
        if history is None:
            history = FrameHistory.filled(frame, inputs.history)
        else:
            history.push(frame)
        last = env.last_action  # the env's, as training fed it (None for a policy that does not read it)
        flat = inputs.actor_input(history.frames, None if last is None else last.numpy())
        obs = TensorDict({"policy": torch.from_numpy(flat)}, batch_size=[envs])
        with torch.inference_mode():
            actions = controller(obs)
        lateral.append((F.lateral_offset(env.params, env.pose[:, 0], env.pose[:, 1]) * side).numpy())
        maps.append(frame)
        omega.append((env.commanded_omega(actions) * side).numpy())
        active.append(running.numpy())
        env.step(actions)
    out = {
        "maps": np.stack(maps, 1),  # (envs, steps, cells_x, cells_y)
        "omega_toward": np.stack(omega, 1),  # rad/s, positive toward the visible row (the left in `corridor`)
        "active": np.stack(active, 1),
        "lateral": np.stack(lateral, 1),  # m, toward the visible row, from the rows' centre line
        "collided": env.collided.numpy(),
        "side": side.numpy(),
        "dt": env.dt,
    }
    env.close()
    return out


def describe_drive(run: dict) -> str:
    alive, dt = run["active"], run["dt"]
    w = np.where(alive, run["omega_toward"], np.nan)[:, : round(1.0 / dt)]
    lateral = np.where(alive, run["lateral"], np.nan)
    drift = lateral - lateral[:, :1]  # m toward the visible row since the start
    at2, at5 = drift[:, round(2.0 / dt)], drift[:, round(5.0 / dt)]
    collided, lasted = run["collided"], alive.sum(1) * dt
    hit = f"collided {collided.sum()}/{len(collided)}"
    if collided.any():
        hit += f" (median after {np.median(lasted[collided]):.1f} s, first {lasted[collided].min():.1f} s)"
    return (
        f"ω toward in the first 1 s mean {np.nanmean(w):+.2f}, largest {np.nanmax(w):+.2f} rad/s; drift toward "
        f"at 2 s median {np.nanmedian(at2):+.3f} m, at 5 s {np.nanmedian(at5):+.3f} m (90th percentile "
        f"{np.nanpercentile(at5, 90):+.3f}); {hit}"
    )


def corridor_stops(run: dict, rm, check: CorridorCheck, min_occupied: int) -> np.ndarray:
    """(envs, steps) bool: the scans RowFollower would stop on with one_sided_corridor, robot by robot
    (each with its own memory, as from a fresh follower at the start)."""
    maps, alive = run["maps"], run["active"]
    stops = np.zeros(alive.shape, dtype=bool)
    for e in range(maps.shape[0]):
        bounds = CorridorBounds(check, rm)
        for t in np.flatnonzero(alive[e]):
            bounds.tick()
            if np.count_nonzero(maps[e, t]) >= min_occupied:  # a sparser map stops before the corridor is judged
                stops[e, t] = bounds.judge(bounds.window.sides(maps[e, t])) is not None
    return stops


def describe_stops(scenario: str, stops: np.ndarray, alive: np.ndarray, grace: int) -> str:
    if scenario == "corridor":
        return f"false stops on {stops.sum()} of {alive.sum()} scans ({stops.sum() / alive.sum():.3%})"
    first = np.where(stops.any(1), stops.argmax(1), np.iinfo(np.int64).max)
    return (
        f"stops by scan {grace + 1} (1.1 s): {np.mean(first <= grace):.0%} of the robots, ever: "
        f"{np.mean(stops.any(1)):.0%}"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", type=int, default=64, help="robots per policy, field and scenario")
    parser.add_argument("--steps", type=int, default=150, help="control steps per drive (0.1 s each)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--draws", type=int, default=256, help="robots on the robust world's own draws, at the end")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    check, min_occupied = CorridorCheck(), WatchdogConfig().min_occupied_cells
    print(f"check: {check}\n")
    for path in POLICIES:
        loaded = load_policy(path)
        rm = loaded.world.row_map
        kind = "in row spacings" if rm.per_row_spacing else "fixed"
        print(f"{path} (trained in the {loaded.world.name} world; row map {kind}):")
        false_stops = scans = 0
        for name, (world_name, fields) in FIELDS.items():
            if world_name is None and loaded.world.name == "default":
                continue  # its own world's field is the training field, above
            world = loaded.world if world_name is None else make_world(world_name)
            world = replace(world, field=replace(world.field, **fields))
            for scenario in SCENARIOS if name != "sparse" else SCENARIOS[:2]:
                run = drive(loaded, world, scenario, args.envs, args.steps, args.seed)
                stops = corridor_stops(run, rm, check, min_occupied)
                if scenario == "corridor" and name != "sparse":
                    false_stops, scans = false_stops + stops.sum(), scans + run["active"].sum()
                print(f"  {name}, {scenario}: {describe_drive(run)}")
                print(f"    check: {describe_stops(scenario, stops, run['active'], check.grace_scans)}", flush=True)
        print(f"  false stops on the corridors but the sparse one: {false_stops} of {scans} scans\n", flush=True)
    # many more scans of normal fields: the robust world's draws (its sparse plants, gaps, spacings, rough
    # ground), driven by the policy that trained on them
    loaded = load_policy(POLICIES[-1])
    run = drive(loaded, loaded.world, "corridor", args.draws, args.steps, args.seed + 1)
    stops = corridor_stops(run, loaded.world.row_map, check, min_occupied)
    print(f"{POLICIES[-1]} on {args.draws} of the robust world's draws: {describe_drive(run)}")
    print(f"  check: {describe_stops('corridor', stops, run['active'], check.grace_scans)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
