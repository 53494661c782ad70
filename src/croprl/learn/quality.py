"""Time to quality: the first snapshot of a run that meets the paper's numbers, and when it was taken.

    python -m croprl.learn.quality RUN_DIR [--trials 15] [--length 100]

The target (issue 3): evaluated by SPEC.md's protocol on 15 trials of a 100 m row with sampled actions,
as in the paper, the policy completes the straight row 15/15 and averages at least 84 m on the training
field (f = 1.8 rad/m, A = 0.20 m), in the run's world. The wall time is the training's own, from launch
(its periodic evaluation included), stamped into each snapshot; checking snapshots costs none of it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import torch

from croprl.evaluate.protocol import evaluate
from croprl.policy.checkpoint import load_checkpoint
from croprl.policy.controller import PolicyController
from croprl.policy.run_config import build_actor, upgrade_config, world_of


def meets_target(actor, cfg: dict, trials: int, length: float, seed: int = 7) -> tuple[bool, dict]:
    world = world_of(cfg)
    result = {}
    for name, field in (("straight", replace(world.field, amplitude=0.0)), ("training", world.field)):
        out = evaluate(
            PolicyController.for_run(actor, cfg, sampled=True, seed=seed),
            world,
            field,
            trials=trials,
            length=length,
            seed=seed,
        )
        result[name] = out["summary"]
        if result["straight"]["success"]["mean"] < 1.0:
            return False, result  # the straight row already fails: no need to drive the curved one
    ok = result["straight"]["success"]["mean"] == 1.0 and result["training"]["distance"]["mean"] >= 0.84 * length
    return ok, result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m croprl.learn.quality", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run_dir")
    parser.add_argument("--trials", type=int, default=15)
    parser.add_argument("--length", type=float, default=100.0)
    args = parser.parse_args(argv)
    snapshots = sorted(Path(args.run_dir, "snapshots").glob("iter_*.pt"))
    if not snapshots:
        print(f"{args.run_dir}: no snapshots (train with --set snapshot_interval=N)", file=sys.stderr)
        return 2
    cfg = upgrade_config(load_checkpoint(snapshots[0])["config"], str(snapshots[0]))
    actor = build_actor(cfg)
    for path in snapshots:
        snap = load_checkpoint(path)
        actor.load_state_dict(snap["actor_state_dict"])
        with torch.inference_mode():
            ok, result = meets_target(actor, cfg, args.trials, args.length)
        training = f"{result['training']['distance']['mean']:.1f} m" if "training" in result else "not driven"
        print(
            f"iteration {snap['iteration']:4d} at {snap['wall_s'] / 60:5.2f} min: straight "
            f"{result['straight']['success']['mean'] * args.trials:.0f}/{args.trials}, training field "
            f"{training} (sampled)" + ("  <- meets the target" if ok else ""),
            flush=True,
        )
        if ok:
            print(f"time to quality: {snap['wall_s'] / 60:.2f} min (iteration {snap['iteration']})")
            return 0
    print("time to quality: not reached by the last snapshot")
    return 1


if __name__ == "__main__":
    sys.exit(main())
