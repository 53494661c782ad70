"""`croprl report`: the paper's experiments as one page, report/REPORT.md, with its figures.

    croprl report                       # everything, from the committed policies and training logs (~15-20 min)
    croprl report --trials 3 --length 10 --out /tmp/report    # a quick smoke version

It evaluates the committed default-preset policy (report/policy.pt), the robust preset's policy
(report/policy_robust.pt), the geometric baseline and the oracle (the robot's limit) on the Table 3
sweep in the `default`, `clean` and `rough` worlds (and in MuJoCo with --mujoco), draws the
paper's figures (training curves of the three settings from the TensorBoard logs under
report/logs/, trajectories of the baseline and the no-history policy, distance box plots, the
downsampling figure) and writes the tables beside the paper's numbers. Every number in the page
is measured by this command; nothing is typed in except the paper's own values.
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
    for world_name, world in worlds.items():
        fields = S.table3_fields(world.field)
        for physics in backends:
            if physics == "mujoco" and world_name != "default":
                continue  # MuJoCo's second opinion is on the honest world only (a sweep takes ~11 min)
            # in MuJoCo the policy's mean actions only: the point there is the physics, not the exploration
            modes = ("deterministic",) if physics == "mujoco" else ("sampled", "deterministic")
            runs = {
                "policy": ({m: policy.controller(m == "sampled", args.seed) for m in modes},
                           policy.history, policy.observation),
                "geometric": ({"deterministic": make_controller("geometric", world)}, 3, "row_map"),
                # the robust preset's policy (issue 13), in this world, not the distribution it trained on
                # the limit: what the robot itself can drive (privileged, not deployable)
                "oracle": ({"deterministic": make_controller("oracle", world)}, 3, "row_map"),
            }
            if robust is not None:
                runs["robust"] = ({m: robust.controller(m == "sampled", args.seed) for m in modes},
                                  robust.history, robust.observation)
            for who, (controllers, history, observation) in runs.items():
                key = f"{who}-{world_name}-{physics}"
                print(f"croprl report: {key} ({len(fields)} fields x {args.trials} trials x {args.length:g} m)",
                      flush=True)
                result = S.run_sweep(controllers, world, fields, args.trials, args.length, args.seed, history,
                                     observation, physics)
                meta = {"controller": who, "world": world_name, "physics": physics, "trials": args.trials,
                        "length": args.length, "seed": args.seed}
                table = S.rows(result, fields, meta)
                S.write(table, {**meta, "seconds": result["seconds"]}, out / "sweeps" / key, key)
                tables[key], timings[key] = (table, result), result["seconds"]
    figures = _figures(args, policy, worlds, tables, curves, out)
    figures.update(_robust_figures(args, out))
    page = _page(args, policy, tables, timings, figures, time.time() - started, robust)
    write_text(out / "REPORT.md", page)
    print(f"wrote {out / 'REPORT.md'} in {time.time() - started:.0f} s")
    return out / "REPORT.md"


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
    controllers = {"baseline (tau = 3)": (policy.controller(True, args.seed), policy.history)}
    if Path(args.no_history_policy).exists():
        other = load_policy(args.no_history_policy)
        controllers["no history (tau = 1)"] = (other.controller(True, args.seed), other.history)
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


def _comparison(tables) -> list[str]:
    """Table 3 at a glance: mean distance per field, ours beside the paper's (and the oracle's, the limit)."""
    cols = [k for k in tables]
    header = "| field | paper (IsaacSim) | " + " | ".join(
        f"{k} ({mode})" for k in cols for mode in dict.fromkeys(r["actions"] for r in tables[k][0])
    ) + " |"
    length = tables[cols[0]][0][0]["length"]
    lines = [f"## Table 3: mean distance along a {length:g} m row (m)", "", header,
             "|" + "---|" * (2 + sum(len(dict.fromkeys(r["actions"] for r in tables[k][0])) for k in cols))]
    first = tables[cols[0]][0]
    for name in dict.fromkeys(r["field"] for r in first):
        paper = next(r for r in first if r["field"] == name)["paper_distance_mean"]
        cells = [f"{paper:.2f}" if paper != "" else "–"]
        for k in cols:
            for r in (r for r in tables[k][0] if r["field"] == name):
                cells.append(f"{r['distance_mean']:.2f} ({r['success_mean'] * r['trials']:.0f}/{r['trials']})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: mean distance (successes / trials). Full tables with std, 95 % CI, time, path length and",
              "lateral deviation follow.", ""]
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
