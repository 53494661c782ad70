"""The paper's generalization sweep (Table 3) for any controller, beside the paper's numbers.

    croprl eval --policy report/policy                 # a trained policy: sampled and mean actions
    croprl eval --controller geometric                 # the classical baseline
    croprl eval --policy RUN --fields "f=2.0,A=0.2; row_spacing=0.8; gaps=0.2" --trials 15 --length 100
    croprl eval --policy RUN --physics mujoco          # the same sweep in MuJoCo physics (croprl[mujoco])

Every trial of every field runs in one batched rollout (`evaluate_fields`), by SPEC.md's protocol:
each trial its own field seed and start, drawn from `--seed`, so every controller meets the same
fields and starts. Results: `sweep.csv` (one row per field and action mode, every figure with its
mean, std and 95 % CI, and the paper's values beside Table 3's own fields: `paper_values`), `sweep.md`
(the same as Markdown tables) and `sweep.yaml` (the full configuration of the run, for reproducing it),
the three rewritten together after each action mode, so a later mode that fails keeps the finished ones
(`complete: false`).
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from dataclasses import fields as settings_of
from dataclasses import replace
from pathlib import Path

import yaml

from croprl.deploy.atomic import AtomicFiles, check_writable
from croprl.world.field import FieldConfig

# Table 3 of the paper (IsaacSim): (f rad/m, A m) -> (mean distance m, std, mean time s, std)
PAPER_TABLE3 = {
    (0.0, 0.0): (100.0, 0.0, 177.49, 0.56),
    (1.8, 0.20): (83.89, 22.72, 149.16, 40.33),
    (2.0, 0.20): (44.99, 32.09, 80.31, 56.99),
    (2.2, 0.20): (36.87, 28.57, 66.19, 50.79),
    (2.4, 0.20): (21.05, 17.50, 38.26, 31.55),
    (2.6, 0.20): (9.46, 8.30, 17.41, 15.21),
    (1.8, 0.21): (56.32, 36.09, 100.63, 64.20),
    (1.8, 0.22): (38.78, 26.19, 69.29, 46.36),
    (1.8, 0.23): (34.65, 26.58, 62.26, 47.53),
    (1.8, 0.24): (19.57, 14.00, 35.67, 25.57),
}

METRICS = ("success", "distance", "path_length", "time", "rms_lateral", "max_lateral")

# --fields keys -> FieldConfig fields
FIELD_KEYS = {
    "f": "frequency",
    "frequency": "frequency",
    "a": "amplitude",
    "amplitude": "amplitude",
    "row_spacing": "row_spacing",
    "spacing": "row_spacing",
    "plant_spacing": "plant_spacing",
    "gaps": "gap_prob",
    "gap_prob": "gap_prob",
    "jitter": "jitter",
    "leaves": "leaves_per_plant",
}


def table3_fields(base: FieldConfig) -> dict[str, FieldConfig]:
    """The ten fields of Table 3, on `base` (the world's field) with f and A set."""
    fields = {"straight": replace(base, amplitude=0.0, frequency=0.0)}
    fields["f=1.8, A=0.20 (training)"] = replace(base, frequency=1.8, amplitude=0.20)
    for f in (2.0, 2.2, 2.4, 2.6):
        fields[f"f={f:.1f}, A=0.20"] = replace(base, frequency=f, amplitude=0.20)
    for a in (0.21, 0.22, 0.23, 0.24):
        fields[f"f=1.8, A={a:.2f}"] = replace(base, frequency=1.8, amplitude=a)
    return fields


def parse_fields(text: str, base: FieldConfig) -> dict[str, FieldConfig]:
    """`table3`, or fields separated by ';', each `key=value` pairs separated by ',' (keys: f, A,
    row_spacing, plant_spacing, gaps, jitter, leaves; `straight` is A=0)."""
    text = (text or "").strip()
    if not text:
        raise ValueError("--fields is empty: give 'table3' or fields like 'f=2.0,A=0.2; row_spacing=0.8'")
    if text.lower() == "table3":
        return table3_fields(base)
    fields = {}
    for item in (part.strip() for part in text.split(";")):
        if not item:
            continue
        if item.lower() == "straight":
            fields["straight"] = replace(base, amplitude=0.0, frequency=0.0)
            continue
        values = {}
        for pair in item.split(","):
            key, sep, value = pair.partition("=")
            name = FIELD_KEYS.get(key.strip().lower())
            if not sep or name is None:
                raise ValueError(f"--fields: cannot read {pair.strip()!r} in {item!r}; keys: {', '.join(FIELD_KEYS)}")
            try:
                values[name] = int(value) if name == "leaves_per_plant" else float(value)
            except ValueError:
                raise ValueError(f"--fields: {key.strip()}={value.strip()!r} is not a number") from None
        fields[", ".join(p.strip() for p in item.split(","))] = replace(base, **values)  # validates the values
    if not fields:
        raise ValueError(f"--fields {text!r} names no field")
    return fields


# the plantation's layout the paper's table was measured on (SPEC.md: the authors' own field); a world's
# leaves, stalks and sensor are its own choices, reported beside the paper's numbers all the same
PAPER_LAYOUT = ("row_spacing", "plant_spacing", "jitter", "gap_prob")
_OTHER_SETTINGS = tuple(s.name for s in settings_of(FieldConfig) if s.name not in ("frequency", "amplitude"))


def paper_values(field: FieldConfig, base: FieldConfig) -> tuple | None:
    """The paper's Table 3 row for `field`, or None where `field` is not one of Table 3's fields.

    One of Table 3's fields is `replace(base, frequency=f, amplitude=A)` for one of the table's ten (f, A),
    `base` being the world's own field: every other setting of `field` equals `base`'s (numbers to within
    1e-9), and `base` has the paper's layout (PAPER_LAYOUT as FieldConfig's defaults). A straight centre line
    (A = 0 or f = 0) is the table's straight row. So `jitter=0.06`, `leaves=10` or 0.9 m rows are other
    fields, however their f and A read."""
    if not (_close(base, FieldConfig(), PAPER_LAYOUT) and _close(field, base, _OTHER_SETTINGS)):
        return None
    f, a = field.frequency, field.amplitude
    if not isinstance(f, float | int) or not isinstance(a, float | int):
        return None  # a drawn (f, A) range is many fields, none of them the table's
    key = (0.0, 0.0) if a == 0 or f == 0 else (f, a)
    return next((row for (tf, ta), row in PAPER_TABLE3.items() if _same(tf, key[0]) and _same(ta, key[1])), None)


def _close(one: FieldConfig, other: FieldConfig, names: tuple[str, ...]) -> bool:
    return all(_same(getattr(one, name), getattr(other, name)) for name in names)


def _same(a, b) -> bool:
    """Equal settings, numbers (and each end of a range) to within 1e-9."""
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    numbers = all(isinstance(v, float | int) and not isinstance(v, bool) for v in (a, b))
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b)) if numbers else a == b


def run_sweep(
    controllers: dict,
    world,
    fields: dict[str, FieldConfig],
    trials: int = 15,
    length: float = 100.0,
    seed: int = 0,
    *,
    physics: str = "kinematic",
    device: str = "cpu",
    finished: Callable[[dict], None] | None = None,
) -> dict:
    """{action mode: {field: evaluate_fields result}} plus timing, for each controller in `controllers`
    ({mode label: croprl.controllers.Controller}, each in an env built for what it reads); every mode meets
    the same fields and starts. `finished`, if given, is called with the sweep so far each time a mode's
    rollout ends (to save it before the next starts)."""
    from croprl.evaluate.protocol import evaluate_fields
    from croprl.sim.physics import BACKENDS

    if physics not in BACKENDS:
        raise ValueError(f"unknown physics {physics!r}; choose one of {', '.join(BACKENDS)}")
    results, seconds = {}, {}
    for mode, controller in controllers.items():
        start = time.time()
        last = [-1.0]

        def progress(fraction, running, mode=mode, start=start, last=last):
            if fraction - last[0] >= 0.0999:  # every ~10 % (fractions step by 1/20 of the cap)
                last[0] = fraction
                print(f"  {mode}: {100 * fraction:3.0f} % of the time cap, {running} trials running, "
                      f"{time.time() - start:5.0f} s", flush=True)

        results[mode] = evaluate_fields(
            controller, world, fields, trials, length, seed, device=device, progress=progress, physics=physics
        )
        seconds[mode] = time.time() - start
        # every trial has ended (most before the time cap): the line says so
        print(f"  {mode}: 100 % done, every trial ended, {seconds[mode]:5.0f} s", flush=True)
        if finished is not None:
            finished({"results": results, "seconds": seconds})
    return {"results": results, "seconds": seconds}


def rows(sweep: dict, fields: dict[str, FieldConfig], meta: dict, base: FieldConfig) -> list[dict]:
    """One CSV row per (action mode, field); the paper's values where the field is Table 3's on `base`, the
    world's own field (`paper_values`)."""
    out = []
    for mode, per_field in sweep["results"].items():
        for name, result in per_field.items():
            field = fields[name]
            row = {"field": name, "frequency": field.frequency, "amplitude": field.amplitude, "actions": mode, **meta}
            for metric in METRICS:
                s = result["summary"][metric]
                row.update({f"{metric}_mean": s["mean"], f"{metric}_std": s["std"], f"{metric}_ci95": s["ci95"]})
            paper = paper_values(field, base)
            names = ("paper_distance_mean", "paper_distance_std", "paper_time_mean", "paper_time_std")
            row.update(dict(zip(names, paper if paper else ("",) * 4, strict=True)))
            out.append(row)
    return out


def markdown(table: list[dict], title: str) -> str:
    """Markdown tables, one per action mode, a row per field, the paper's columns beside ours."""
    lines = [f"## {title}", ""]
    if any(float(r["length"]) != 100.0 for r in table):
        lines += ["(The paper's columns are its 100 m rows; these rows are shorter or longer.)", ""]
    for mode in dict.fromkeys(r["actions"] for r in table):
        lines += [
            f"**{mode} actions**",
            "",
            "| field | success | distance (m) | 95 % CI | time (s) | path (m) | RMS lateral (m) | max lateral (m) "
            "| paper distance (m) | paper time (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in (r for r in table if r["actions"] == mode):
            has_paper = r["paper_distance_mean"] != ""
            paper_d = f"{r['paper_distance_mean']:.2f} ± {r['paper_distance_std']:.2f}" if has_paper else "–"
            paper_t = f"{r['paper_time_mean']:.2f} ± {r['paper_time_std']:.2f}" if has_paper else "–"
            lines.append(
                f"| {r['field']} | {r['success_mean'] * r['trials']:.0f}/{r['trials']} "
                f"| {r['distance_mean']:.2f} ± {r['distance_std']:.2f} | ± {r['distance_ci95']:.2f} "
                f"| {r['time_mean']:.2f} ± {r['time_std']:.2f} | {r['path_length_mean']:.2f} "
                f"| {r['rms_lateral_mean']:.3f} | {r['max_lateral_mean']:.3f} | {paper_d} | {paper_t} |"
            )
        lines.append("")
    return "\n".join(lines)


def write(table: list[dict], config: dict, out_dir: Path, title: str) -> dict[str, Path]:
    """sweep.csv, sweep.md and sweep.yaml in `out_dir`, the three replaced together or not at all."""
    paths = {"csv": out_dir / "sweep.csv", "md": out_dir / "sweep.md", "yaml": out_dir / "sweep.yaml"}
    with AtomicFiles() as files:
        writer = csv.DictWriter(files.open(paths["csv"], "w", newline=""), fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
        files.open(paths["md"], "w").write(markdown(table, title))
        files.open(paths["yaml"], "w").write(yaml.safe_dump(config, sort_keys=False))
    return paths


# ----------------------------------------------------------------------------------------------
# Command line: croprl eval
# ----------------------------------------------------------------------------------------------


def evaluate_from_args(args) -> dict:
    """`croprl eval`: build the controller(s) and the world, run the sweep, write and print the tables."""
    from croprl.config_spec import SEED, check_value, number, whole
    from croprl.controllers import make_controller
    from croprl.world import load_world
    from croprl.world.field import MAX_ROW_LENGTH

    check_value("--trials", args.trials, whole(at_least=1))
    check_value("--length (m, the row)", args.length, number(above=0.0, at_most=MAX_ROW_LENGTH))
    check_value("--seed", args.seed, SEED)
    from croprl.sim.device import check_device

    check_device(args.device)
    if args.policy:
        from croprl.policy.controller import load_policy

        # --world also says what a plain rsl-rl checkpoint (no croprl config) was trained in
        policy = load_policy(args.policy, device=args.device, world=args.world)
        world = load_world(args.world) if args.world else policy.world
        modes = ("sampled", "deterministic") if args.actions == "both" else (args.actions,)
        controllers = {mode: policy.controller(sampled=mode == "sampled", seed=args.seed) for mode in modes}
        name = f"policy {policy.path}"
        label = Path(args.policy).stem if Path(args.policy).is_file() else Path(args.policy).name
    else:
        world = load_world(args.world or "default")
        controllers = {"deterministic": make_controller(args.controller, world)}
        name, label = f"controller {args.controller}", args.controller
    fields = parse_fields(args.fields, world.field)
    out_dir = Path(args.out or f"eval/{label}-{world.name}-{args.physics}")
    check_writable(out_dir / "sweep.csv", "--out")  # before the sweep, not after its minutes
    print(
        f"croprl eval: {name}, {world.name} world, {args.physics} physics, {len(fields)} fields x {args.trials} "
        f"trials x {args.length:g} m, actions: {', '.join(controllers)}",
        flush=True,
    )
    meta = {"controller": name, "world": world.name, "physics": args.physics, "trials": args.trials,
            "length": args.length, "seed": args.seed}
    title = f"{name}: {world.name} world, {args.physics} physics, {args.trials} trials x {args.length:g} m"
    title += f", seed {args.seed}"
    saved = {}

    def save(sweep: dict) -> None:
        # after each action mode: a later mode that fails (or a disk that fills) keeps the finished ones
        done = list(sweep["results"])
        config = {**meta, "fields": {k: _field_dict(v) for k, v in fields.items()}, "seconds": sweep["seconds"],
                  "actions": done, "complete": done == list(controllers), "world_config": world.to_dict()}
        saved["table"] = rows(sweep, fields, meta, world.field)
        saved["paths"] = write(saved["table"], config, out_dir, title)

    sweep = run_sweep(
        controllers, world, fields, args.trials, args.length, args.seed, physics=args.physics, device=args.device,
        finished=save,
    )
    table, paths = saved["table"], saved["paths"]
    print(markdown(table, title))
    total = sum(sweep["seconds"].values())
    print(f"sweep took {total:.0f} s ({', '.join(f'{m} {s:.0f} s' for m, s in sweep['seconds'].items())}); "
          f"wrote {paths['csv']}, {paths['md']}, {paths['yaml']}")
    return {"table": table, "sweep": sweep, "paths": paths, "fields": fields, "world": world}


def _field_dict(field: FieldConfig) -> dict:
    from dataclasses import asdict

    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(field).items()}
