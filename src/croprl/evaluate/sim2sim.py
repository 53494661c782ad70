"""The Table 3 sweep in MuJoCo, timed: `python -m croprl.evaluate.sim2sim --sweep --policy runs/<run>`.

Runs SPEC.md's evaluation protocol (10 fields x 15 trials x 100 m by default) for one controller in
MuJoCo, optionally in the kinematic backend too (`--batched`), and prints each backend's table and
wall time. `croprl eval --physics mujoco` is the full report; this is the backends' own timing tool.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

from croprl.world import WORLDS, make_world

# SPEC.md's Table 3 fields: (f rad/m, A m)
TABLE3 = ((0.0, 0.0), (1.8, 0.20), (2.0, 0.20), (2.2, 0.20), (2.4, 0.20), (2.6, 0.20),
          (1.8, 0.21), (1.8, 0.22), (1.8, 0.23), (1.8, 0.24))  # fmt: skip


def table3_fields(world) -> dict:
    return {f"f={f:.1f} A={a:.2f}": replace(world.field, frequency=f, amplitude=a) for f, a in TABLE3}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m croprl.evaluate.sim2sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sweep", action="store_true", help="run the Table 3 sweep (the only action)")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--policy", help="a run directory or checkpoint (its mean actions, or --sampled)")
    source.add_argument("--controller", help="a built-in controller by name, e.g. geometric")
    parser.add_argument("--sampled", action="store_true", help="sample the policy's actions (the paper's way)")
    parser.add_argument("--world", default="default", choices=WORLDS)
    parser.add_argument("--trials", type=int, default=15)
    parser.add_argument("--length", type=float, default=100.0, help="m")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="MuJoCo threads")
    parser.add_argument("--batched", action="store_true", help="also run croprl's batched simulator, for comparison")
    parser.add_argument("--json", help="write both tables and the wall times here")
    args = parser.parse_args(argv)
    if not args.sweep:
        parser.error("nothing to do: pass --sweep")
    world = make_world(args.world)
    if args.policy:
        from croprl.policy.controller import load_policy

        loaded = load_policy(args.policy, world=world)
        controller = loaded.controller(args.sampled)  # it reads its own frames and row map, in either backend
    else:
        from croprl.controllers import make_controller

        controller = make_controller(args.controller, world)
    fields = table3_fields(world)
    from croprl.evaluate.protocol import evaluate_fields

    options = {"threads": args.threads}
    physics = {"mujoco": lambda: evaluate_fields(controller, world, fields, args.trials, args.length, args.seed,
                                                 physics="mujoco", physics_options=options)}
    if args.batched:
        physics["kinematic"] = lambda: evaluate_fields(controller, world, fields, args.trials, args.length, args.seed)
    report = {}
    for backend, run in physics.items():
        start = time.perf_counter()
        results = run()
        wall = time.perf_counter() - start
        print(f"\n{backend}: {len(fields)} fields x {args.trials} trials x {args.length:g} m in {wall:.0f} s wall")
        print(f"{'field':<16} {'success':>7} {'dist (m)':>9} {'std':>6} {'time (s)':>9} {'std':>6} {'rms lat':>8}")
        for name, r in results.items():
            s = r["summary"]
            print(
                f"{name:<16} {s['success']['mean']:7.2f} {s['distance']['mean']:9.2f} {s['distance']['std']:6.2f}"
                f" {s['time']['mean']:9.2f} {s['time']['std']:6.2f} {s['rms_lateral']['mean']:8.3f}"
            )
        report[backend] = {"wall_s": wall, "summary": {name: r["summary"] for name, r in results.items()}}
    if args.json:
        with open(args.json, "w") as out:
            json.dump(report, out, indent=1)


if __name__ == "__main__":
    main()
