"""Issue 13's targets for a robust policy, measured: a benchmark, not a test (it takes ~30 min).

    python scripts/robust_targets.py [--policy report/policy_robust.pt] [--baseline report/policy.pt]
                                     [--out eval/robust_targets] [--skip mujoco] [--trials 15]

Each part is one sweep (15 trials x 100 m per field, seed 0, the kinematic physics unless it says
MuJoCo) and is saved to <out>/<part>.json as it finishes, so a rerun reuses what is there (delete a
file to measure it again). At the end every target is printed as PASS or FAIL with its numbers, and
<out>/targets.md holds the table:

- default world, mean actions: 15/15 on every Table 3 field and on the five held-out fields;
- default world, sampled actions: >= 14/15 on every Table 3 field;
- MuJoCo, default world, mean actions: >= 14/15 on every Table 3 field;
- rough world, mean actions: within one trial of the oracle on every Table 3 field;
- default world: no Table 3 field worse than the baseline policy (report/policy.pt).

A field the oracle (the privileged planner, the robot's limit) does not drive 15/15 in a world is
out of that world's targets, and the table says so.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from croprl.controllers import make_controller
from croprl.evaluate.sweep import run_sweep, table3_fields
from croprl.policy.controller import load_policy
from croprl.world import load_world

HELD_OUT = {  # issue 13's named held-out fields, on the default field
    "0.90 m rows": {"row_spacing": 0.90},
    "0.15 m plants": {"plant_spacing": 0.15},
    "f=2.8, A=0.15": {"frequency": 2.8, "amplitude": 0.15},
    "f=1.5, A=0.30": {"frequency": 1.5, "amplitude": 0.30},
    "straight, 25 % missing": {"frequency": 0.0, "amplitude": 0.0, "gap_prob": 0.25},
}


def successes(result: dict) -> dict[str, int]:
    """{field: successful trials} of one mode's evaluate_fields result."""
    return {name: int(sum(bool(ok) for ok in r["trials"]["success"])) for name, r in result.items()}


def measure(out: Path, part: str, controller_fn, world_name: str, fields: dict, trials: int, physics="kinematic",
            length: float = 100.0):
    path = out / f"{part}.json"
    if path.is_file():
        print(f"{part}: reusing {path}", flush=True)
        return json.loads(path.read_text())
    world = load_world(world_name)
    fields = {name: replace(world.field, **changes) for name, changes in fields.items()}
    controller = controller_fn(world)
    print(f"{part}: {world.name} world, {physics} physics, {len(fields)} fields x {trials} trials x {length:g} m",
          flush=True)
    start = time.time()
    sweep = run_sweep({part: controller}, world, fields, trials, length, 0, physics=physics)
    counts = successes(sweep["results"][part])
    record = {"part": part, "world": world.name, "physics": physics, "trials": trials, "length": length,
              "successes": counts, "seconds": time.time() - start}
    path.write_text(json.dumps(record, indent=2))
    return record


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="report/policy_robust.pt")
    parser.add_argument("--baseline", default="report/policy.pt")
    parser.add_argument("--out", default="eval/robust_targets")
    parser.add_argument("--trials", type=int, default=15)
    parser.add_argument("--length", type=float, default=100.0, help="m per row (the targets are on 100 m rows)")
    parser.add_argument("--skip", nargs="*", default=[], choices=("mujoco", "rough", "baseline"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n = args.trials
    policy = load_policy(args.policy)
    table3 = {name: {"frequency": f.frequency, "amplitude": f.amplitude}
              for name, f in table3_fields(load_world("default").field).items()}

    def policy_fn(sampled: bool):
        return lambda world: policy.controller(sampled=sampled, seed=0)

    def oracle_fn(world):
        return make_controller("oracle", world)

    everywhere = {**table3, **HELD_OUT}

    def part(name, controller_fn, world, fields, physics="kinematic"):
        return measure(out, name, controller_fn, world, fields, n, physics, args.length)

    parts = {
        "default_mean": part("default_mean", policy_fn(False), "default", everywhere),
        "default_sampled": part("default_sampled", policy_fn(True), "default", table3),
        "oracle_default": part("oracle_default", oracle_fn, "default", everywhere),
    }
    if "mujoco" not in args.skip:
        parts["mujoco_mean"] = part("mujoco_mean", policy_fn(False), "default", table3, "mujoco")
    if "rough" not in args.skip:
        parts["rough_mean"] = part("rough_mean", policy_fn(False), "rough", table3)
        # the oracle reads the true pose, never a scan, and the rough ground tilts only the scans: its
        # rough-world trials are its default-world trials (tests/test_terrain.py checks it), not measured twice
        parts["oracle_rough"] = {**parts["oracle_default"], "world": "rough", "seconds": 0.0, "successes": {
            name: count for name, count in parts["oracle_default"]["successes"].items() if name in table3}}
    if "baseline" not in args.skip:
        baseline = load_policy(args.baseline)
        parts["baseline_mean"] = part("baseline_mean", lambda w: baseline.controller(sampled=False, seed=0), "default",
                                      table3)

    lines = [f"# Issue 13 targets: {args.policy}", "", f"{n} trials x {args.length:g} m per field, seed 0.", "",
             "| target | field | policy | needed | oracle | result |", "|---|---|---|---|---|---|"]
    failed = 0

    def check(target: str, field: str, got: int, needed: str, ok: bool, oracle_part: str | None):
        nonlocal failed
        oracle = parts.get(oracle_part, {}).get("successes", {}).get(field) if oracle_part else None
        if oracle is not None and oracle < n and "oracle" not in target:
            verdict = f"out of target (oracle {oracle}/{n})"
        else:
            verdict = "PASS" if ok else "FAIL"
            failed += verdict == "FAIL"
        lines.append(f"| {target} | {field} | {got}/{n} | {needed} | {'' if oracle is None else f'{oracle}/{n}'} "
                     f"| {verdict} |")

    for field, got in parts["default_mean"]["successes"].items():
        check("default, mean", field, got, f"{n}/{n}", got == n, "oracle_default")
    for field, got in parts["default_sampled"]["successes"].items():
        check("default, sampled", field, got, f">= {n - 1}/{n}", got >= n - 1, "oracle_default")
    if "mujoco_mean" in parts:
        for field, got in parts["mujoco_mean"]["successes"].items():
            check("MuJoCo, mean", field, got, f">= {n - 1}/{n}", got >= n - 1, None)
    if "rough_mean" in parts:
        for field, got in parts["rough_mean"]["successes"].items():
            oracle = parts["oracle_rough"]["successes"][field]
            check("rough, mean (vs oracle)", field, got, f">= {oracle - 1}/{n}", got >= oracle - 1, None)
    if "baseline_mean" in parts:
        for field, got in parts["default_mean"]["successes"].items():
            if field in parts["baseline_mean"]["successes"]:
                base = parts["baseline_mean"]["successes"][field]
                check("default, >= baseline", field, got, f">= {base}/{n} (baseline)", got >= base, None)
    seconds = sum(p["seconds"] for p in parts.values())
    lines += ["", f"{failed} target(s) failed; measured in {seconds:.0f} s of sweeps."]
    text = "\n".join(lines)
    (out / "targets.md").write_text(text + "\n")
    print(text)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
