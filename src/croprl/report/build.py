"""`croprl report`: the paper's experiments as one page, report/REPORT.md, with its figures.

    croprl report                       # everything, from the committed policies and training logs (~15-20 min)
    croprl report --trials 3 --length 10 --out /tmp/report    # a quick smoke version

It evaluates the committed default-preset policy (report/policy.pt), the robust preset's policy
(report/policy_robust.pt), the geometric baseline and the oracle (the robot's limit) on the Table 3
sweep in the `default`, `clean` and `rough` worlds (and in MuJoCo with --mujoco), draws the
paper's figures (training curves of the three settings from the TensorBoard logs under
report/logs/, trajectories of the baseline and the no-history policy, distance box plots, the
downsampling figure) and writes the page: first Table 3's successes as a heat map (croprl.report.heatmap), then
a compact table per world and physics beside the paper's numbers (for Table 3's own fields only), then each
sweep's full table. Every number in the page is measured by this command; nothing is typed in except the
paper's own values. Each sweep is announced as `sweep k of N` with the time so far and an ETA.
"""

from __future__ import annotations

import time
from pathlib import Path

from croprl.deploy.atomic import check_writable, write_text
from croprl.evaluate import sweep as S

SETTINGS = {"baseline": "baseline (tau = 3, row maps)", "no-history": "no history (tau = 1)",
            "no-downsampling": "no downsampling (raw points)"}  # report/logs/<setting>: the `paper` preset's runs


def build(args) -> Path:
    from croprl.controllers import make_controller
    from croprl.policy.controller import load_policy
    from croprl.report.heatmap import success_heatmap
    from croprl.world import make_world

    out = Path(args.out)
    check_writable(out / "REPORT.md", "--out")  # before the sweeps, not after their minutes
    policy = load_policy(args.policy)
    robust = load_policy(args.robust_policy) if args.robust_policy and Path(args.robust_policy).exists() else None
    curves = _training_logs(Path(args.logs))  # checked before the long sweeps, not after
    started = time.time()
    # the built-in worlds, whatever the policy trained in: every column names the world it was measured in
    worlds = {name: make_world(name) for name in ("default", "clean", "rough")}
    tables, timings = {}, {}
    backends = ("kinematic", "mujoco") if args.mujoco else ("kinematic",)
    # MuJoCo's second opinion is on the honest world only (a sweep takes ~11 min)
    planned = [(w, p) for w in worlds for p in backends if p == "kinematic" or w == "default"]
    total, sweep_number = len(planned) * (3 + (robust is not None)), 0  # policy, geometric, oracle (+ robust)
    for world_name, world in worlds.items():
        fields = S.table3_fields(world.field)
        for physics in backends:
            if (world_name, physics) not in planned:
                continue
            # in MuJoCo the policy's mean actions only: the point there is the physics, not the exploration
            modes = ("deterministic",) if physics == "mujoco" else ("sampled", "deterministic")
            # each controller says what it reads (a policy its own frames and row map): run_sweep builds for it
            runs = {
                "policy": {m: policy.controller(m == "sampled", args.seed) for m in modes},
                "geometric": {"deterministic": make_controller("geometric", world)},
                # the limit: what the robot itself can drive (privileged, not deployable)
                "oracle": {"deterministic": make_controller("oracle", world)},
            }
            if robust is not None:
                # the robust preset's policy (issue 13), in this world, not the distribution it trained on
                runs["robust"] = {m: robust.controller(m == "sampled", args.seed) for m in modes}
            for who, controllers in runs.items():
                key = f"{who}-{world_name}-{physics}"
                sweep_number += 1
                what = f"{key}, {len(fields)} fields x {args.trials} trials x {args.length:g} m"
                print(progress_line(sweep_number, total, what, time.time() - started), flush=True)
                result = S.run_sweep(controllers, world, fields, args.trials, args.length, args.seed, physics=physics)
                meta = {"controller": who, "world": world_name, "physics": physics, "trials": args.trials,
                        "length": args.length, "seed": args.seed}
                table = S.rows(result, fields, meta, world.field)
                S.write(table, {**meta, "seconds": result["seconds"]}, out / "sweeps" / key, key)
                tables[key], timings[key] = (table, result), result["seconds"]
    figures = _figures(args, policy, worlds, tables, curves, out)
    figures.update(_robust_figures(args, out))
    figures["heatmap"] = str(success_heatmap({k: table for k, (table, _) in tables.items()},
                                             out / "figures" / "table3_heatmap.png"))
    page = _page(args, policy, tables, timings, figures, time.time() - started, robust)
    write_text(out / "REPORT.md", page)
    print(f"wrote {out / 'REPORT.md'} in {time.time() - started:.0f} s")
    return out / "REPORT.md"


def progress_line(k: int, total: int, what: str, elapsed: float) -> str:
    """`croprl report: sweep k of N: WHAT ... (elapsed, ETA)`, before sweep k; the ETA is the mean of the
    sweeps so far times those left (a rough one: a MuJoCo sweep takes several kinematic ones' time)."""
    eta = f"ETA {_duration(elapsed / (k - 1) * (total - k + 1))}" if k > 1 else "ETA after the first sweep"
    return f"croprl report: sweep {k} of {total}: {what} ... ({_duration(elapsed)} elapsed, {eta})"


def _duration(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    return f"{minutes} min {secs:02d} s" if minutes else f"{secs} s"


def _training_logs(logs: Path) -> dict[str, Path]:
    """{setting label: its TensorBoard run}, for the settings whose logs exist; unreadable logs are an error."""
    from croprl.report.curves import read_scalars

    runs = {label: logs / setting for setting, label in SETTINGS.items() if (logs / setting).is_dir()}
    for run in runs.values():
        read_scalars(run)
    return runs


def _budgets(runs: dict) -> dict[str, int]:
    """{setting label: the environment steps its run logged}: whether the curves are equal budgets."""
    from croprl.report.curves import read_curves

    return {label: max((max(steps) for steps, _ in read_curves(run).values() if steps), default=0)
            for label, run in runs.items()}


def _figures(args, policy, worlds, tables, runs: dict, out: Path) -> dict[str, str]:
    from croprl.policy.controller import load_policy
    from croprl.report import figures
    from croprl.report.curves import plot_learning_curves

    made = {}
    if runs:
        made["curves"] = str(plot_learning_curves(runs, out / "figures" / "training_curves.png",
                                                  title="the paper's three settings, default world"))
        made["budgets"] = _budgets(runs)
    world = worlds["default"]
    controllers = {"baseline (tau = 3)": policy.controller(True, args.seed)}
    if Path(args.no_history_policy).exists():
        other = load_policy(args.no_history_policy)
        controllers["no history (tau = 1)"] = other.controller(True, args.seed)
    trajectory_stats = figures.trajectory_figure(
        controllers, world, out / "figures" / "trajectories.png", trials=10, length=min(10.0, args.length),
        seed=args.seed,
    )
    made["trajectories"] = str(out / "figures" / "trajectories.png")
    made["trajectory_stats"] = trajectory_stats
    fields = S.table3_fields(world.field)
    specs = {name: {"frequency": f.frequency, "amplitude": f.amplitude} for name, f in fields.items()}
    for who, mode in (("policy", "sampled"), ("geometric", "deterministic")):
        _, result = tables[f"{who}-default-kinematic"]
        path = out / "figures" / f"boxplots_{who}.png"
        figures.distance_boxplots(result["results"][mode], specs, path, title=f"{who}, {mode} actions, default world")
        made[f"boxes_{who}"] = str(path)
    made["downsampling"] = str(figures.downsampling_figure(world, out / "figures" / "downsampling.png", seed=args.seed))
    return made


def _robust_figures(args, out: Path) -> dict[str, str]:
    """The robust policy's training curve (its TensorBoard run, LOGS/robust) and its time-to-quality
    curve (scripts/time_to_quality.py's JSON beside the policy), where they exist."""
    from croprl.report.curves import plot_learning_curves, plot_time_to_quality

    made = {}
    run = Path(args.logs) / "robust"
    if run.is_dir():
        made["robust_curve"] = str(plot_learning_curves({"robust": run}, out / "figures" / "training_curve_robust.png",
                                                        title="robust preset: validation on its own distribution"))
    quality = Path(args.robust_policy).with_name("time_to_quality.json") if args.robust_policy else None
    if quality is not None and quality.is_file():
        made["time_to_quality"] = str(plot_time_to_quality(quality, out / "figures" / "time_to_quality.png"))
    return made


def _page(args, policy, tables, timings, figures: dict, seconds: float, robust=None) -> str:
    cfg = policy.config
    rel = {k: Path(v).relative_to(Path(args.out)).as_posix() for k, v in figures.items() if isinstance(v, str)}
    lines = [
        "# croprl: the paper's experiments, measured",
        "",
        "Generated by `croprl report` (every number below is measured by it; the paper's values are quoted from",
        f"its Table 3). Regenerate everything with `croprl report{' --mujoco' if args.mujoco else ''}` (about "
        f"{seconds / 60:.0f} min on this 2-core CPU); reproduce one table with",
        f"`croprl eval --policy {args.policy}` or `croprl eval --controller geometric`.",
        "",
        *_glance(rel),
        "## Setup",
        "",
        f"- Policy: `{args.policy}`, trained by `croprl train --seed {cfg['seed']}` (preset `{cfg['preset']}`: "
        f"{cfg['env']['num_envs']} envs, {cfg['iterations']} PPO iterations, actor {cfg['actor']['hidden_dims']}, "
        f"history tau = {cfg['env']['history']}) on the paper's training field (f = 1.8 rad/m, A = 0.20 m) in the "
        f"`{policy.world.name}` world; the checkpoint with the best periodic evaluation on the training field.",
        *([f"- Robust policy: `{args.robust_policy}`, trained by `croprl train --preset robust` "
           f"({robust.config['iterations']} iterations, curriculum {robust.config.get('curriculum')}) over the "
           "`robust` world's distribution (croprl.world.robust_world), reported here in the built-in worlds, "
           "never in the distribution it trained on."] if robust is not None else []),
        "- Baseline: `croprl.controllers.geometric` (vertical-return filter, windowed row tracking, PD steering),",
        "  tuned on the training field only.",
        "- Oracle (the limit, NOT deployable): `croprl.controllers.oracle`, a sampling MPC that reads the true pose,",
        "  the field's centre line and the robot's own lag, gain and slip and keeps the footprint's corners inside",
        "  the corridor. A field it cannot drive is beyond the robot; every other column reads against it.",
        "- Worlds: `default` (leaves, range noise, dropout, 0.15 s lag, yaw gain 0.9, slip) is the honest one;",
        "  `clean` (bare stalks, ideal sensor, lag 0.1 s only) is the idealized world, reported beside it;",
        "  `rough` is the default world on uneven ground (the body and LiDAR roll and pitch by a few degrees,",
        "  croprl.sim.terrain).",
        f"- Protocol (SPEC.md): {args.trials} trials per field on {args.length:g} m rows, each trial its own field",
        "  seed and start (x = 0, lateral U(-0.05, 0.05) m, heading U(-5, 5) deg from the row tangent), seed "
        f"{args.seed}; the same fields and starts for every controller. 'Sampled' actions are drawn from the",
        "  policy's Gaussian (as the paper did), 'deterministic' are its mean.",
        "",
    ]
    lines += _comparison(tables)
    for key, (table, _) in tables.items():
        lines += [S.markdown(table, key), ""]
    lines += ["## Timing", ""]
    for key, secs in timings.items():
        lines.append(f"- {key}: " + ", ".join(f"{m} {s:.0f} s" for m, s in secs.items()))
    lines += ["", "## Figures", ""]
    budgets = figures.get("budgets") or {}
    if len(set(budgets.values())) == 1:
        budget = f"equal budgets of {next(iter(budgets.values())):,} environment steps each"
    else:
        budget = "not equal budgets: " + ", ".join(f"{label} {steps:,} steps" for label, steps in budgets.items())
    captions = {
        "curves": "Training curves of the paper's three settings (return, training distance and periodic "
        f"evaluation against environment steps), from the TensorBoard logs under report/logs/: {budget}.",
        "trajectories": "Trajectories of 10 trials along a 10 m row, straight and curved: lateral deviation from "
        "the corridor centre against x (the rows at ±row_spacing/2); x marks a collision.",
        "boxes_policy": "Distance along the row against frequency (A = 0.20) and amplitude (f = 1.8): the policy, "
        "sampled actions, with the paper's means.",
        "boxes_geometric": "The same for the geometric baseline.",
        "robust_curve": "The robust preset's training: return, training distance and its periodic validation on "
        "fields, robots and sensors drawn from its own distribution (what selects its checkpoint), against "
        "environment steps.",
        "time_to_quality": "Time to quality of the robust preset: Table 3 successes (mean actions, default world) of "
        "the run's snapshots against the wall time since launch (scripts/time_to_quality.py).",
        "downsampling": "Five scans along a drive (top view of the middle-channel points) above their 30 x 30 "
        "row maps.",
    }
    for key, caption in captions.items():
        if key in rel:
            lines += [f"![{key}]({rel[key]})", "", caption, ""]
    stats = figures.get("trajectory_stats")
    if stats:
        lines += ["Trajectory statistics (10 trials, 10 m):", "", "| policy | field | success | mean distance (m) "
                  "| RMS lateral (m) |", "|---|---|---|---|---|"]
        for who, per_field in stats.items():
            for name, s in per_field.items():
                lines.append(f"| {who} | {name} | {s['success']:.2f} | {s['mean_distance']:.2f} | "
                             f"{s['rms_lateral']:.3f} |")
        lines.append("")
    lines += _differences()
    return "\n".join(lines)


def _glance(rel: dict[str, str]) -> list[str]:
    """The page's first figure: Table 3's successes by field and controller, a panel per world and physics."""
    if "heatmap" not in rel:
        return []
    return ["## Table 3 at a glance", "", f"![Table 3 successes by field and controller]({rel['heatmap']})", "",
            "Successes per Table 3 field (colour: the success rate; in each cell successes / trials and the mean "
            "distance), a column per controller and action mode, the oracle (the robot's limit, not deployable) "
            "last, a panel per world and physics. The controllers and worlds are described under Setup; the tables "
            "below hold the same numbers with the paper's beside them.", ""]


MAX_COLUMNS = 8  # a table a page can show: field, the paper's value and six controller columns


def _comparison(tables) -> list[str]:
    """Table 3 compactly: a table per world and physics, mean distance (successes / trials) per field and
    controller, the paper's value first (for Table 3's fields only) and the oracle last."""
    from croprl.report.heatmap import field_names, labels, panels

    first = next(row for table, _ in tables.values() for row in table)
    lines = [f"## Table 3: mean distance along a {first['length']:g} m row (m)", "",
             "Cells: mean distance (successes / trials). 'paper' is IsaacSim's mean distance on its 100 m rows, given "
             "only for Table 3's own fields (the world's field with the table's f and A, croprl.evaluate.sweep."
             "paper_values). Full tables with std, 95 % CI, time, path length and lateral deviation follow.", ""]
    for (world, physics), columns in panels({k: table for k, (table, _) in tables.items()}).items():
        names = field_names(columns)
        paper = {r["field"]: r["paper_distance_mean"] for rows in columns.values() for r in rows
                 if r["paper_distance_mean"] != ""}  # a field's paper value: the same in every column
        shown = bool(paper)
        width = MAX_COLUMNS - 1 - shown
        keys, heads = list(columns), labels(columns, " ")
        for start in range(0, len(keys), width):  # more controllers than a table holds: several tables
            chunk = keys[start:start + width]
            lines += [f"### {world} world, {physics} physics", "",
                      "| field | " + ("paper (IsaacSim, 100 m) | " if shown else "")
                      + " | ".join(heads[start:start + width]) + " |",
                      "|" + "---|" * (1 + shown + len(chunk))]
            for name in names:
                cells = [f"{float(paper[name]):.2f}" if name in paper else "–"] if shown else []
                for key in chunk:
                    row = next((r for r in columns[key] if r["field"] == name), None)
                    cells.append("–" if row is None else f"{float(row['distance_mean']):.2f} "
                                 f"({round(float(row['success_mean']) * int(row['trials']))}/{row['trials']})")
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
            lines.append("")
    return lines


def _differences() -> list[str]:
    return [
        "## How this simulator differs from the paper's IsaacSim setup",
        "",
        "- Geometry: plants are analytic cylinders with planar leaf quads generated from a counter-based hash,",
        "  not meshes; the LiDAR is an analytic caster (agrees with Intel Embree on 99.995 % of rays,",
        "  `scripts/caster_agreement.py`), scans are instantaneous (no motion distortion within a revolution).",
        "- Robot: a kinematic skid-steer model (first-order yaw-rate lag, yaw gain, outward slip), not a",
        "  multibody simulation; the `mujoco` physics drives the same policies in MuJoCo as a second opinion.",
        "- Sensor: range noise, dropout and leaves in the `default` world are our choices (the paper gives none);",
        "  the `clean` world is closer to an idealized IsaacSim scene.",
        "- Reward: progress along the row instead of the paper's sum of speeds (SPEC.md), and the paper's",
        "  unspecified values (sigma, episode length) are SPEC.md's.",
        "- Training: the default `cpu` preset (256 envs, smaller actor, privileged critic) trains in minutes on 2",
        "  cores; the `paper` preset is Table 2 as written.",
        "",
        "Not redrawn: the paper's pipeline and method diagrams (Figs. 1-2) are drawings, not measurements; the",
        "module tour in README.md says the same in text.",
        "",
    ]
