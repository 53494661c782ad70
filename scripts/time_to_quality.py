"""Time to quality of a run: Table 3 successes of each snapshot against the wall time since launch.

    python scripts/time_to_quality.py RUN_DIR [--trials 5] [--length 100] [--out report/time_to_quality.json]

A run keeps snapshots when its config's snapshot_interval > 0 (the robust preset: every 50
iterations), each stamped with the wall time since launch (its periodic evaluation included; checking
snapshots here costs the run nothing). Each snapshot drives the ten Table 3 fields of the default
world with mean actions, the same fields and starts for all; the JSON holds every point, and
`croprl report` draws it (croprl.report.curves.plot_time_to_quality) when it sits beside the robust policy.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from croprl.evaluate.sweep import run_sweep, table3_fields
from croprl.policy.checkpoint import load_checkpoint
from croprl.policy.controller import PolicyController
from croprl.policy.run_config import build_actor, upgrade_config
from croprl.world import load_world


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--length", type=float, default=100.0)
    parser.add_argument("--world", default="default")
    parser.add_argument("--out", type=Path, default=Path("report/time_to_quality.json"))
    args = parser.parse_args(argv)
    snapshots = sorted((args.run_dir / "snapshots").glob("iter_*.pt"))
    if not snapshots:
        print(f"error: {args.run_dir}/snapshots holds no snapshots (train with snapshot_interval > 0)", file=sys.stderr)
        return 2
    world = load_world(args.world)
    fields = table3_fields(world.field)
    points = []
    for path in snapshots:
        payload = load_checkpoint(path)
        cfg = upgrade_config(payload["config"], str(path))
        actor = build_actor(cfg)
        actor.load_state_dict(payload["actor_state_dict"])
        actor.eval()
        start = time.time()
        sweep = run_sweep({"deterministic": PolicyController.for_run(actor, cfg, sampled=False, seed=0)}, world, fields,
                          args.trials, args.length, 0)
        per_field = {name: round(r["summary"]["success"]["mean"] * args.trials)
                     for name, r in sweep["results"]["deterministic"].items()}
        points.append({"iteration": payload["iteration"], "wall_s": payload["wall_s"],
                       "successes": sum(per_field.values()), "per_field": per_field})
        print(f"iteration {payload['iteration']:5d} at {payload['wall_s'] / 60:5.1f} min: "
              f"{points[-1]['successes']}/{args.trials * len(fields)} ({time.time() - start:.0f} s to check)",
              flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"run": str(args.run_dir), "world": world.name, "trials": args.trials,
                                    "length": args.length, "points": points}, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
