"""The `croprl` command line: `scan`, `bench`, `train`, `eval`, `report`, `export`, `replay`, `play`, `world`.

Each command imports what it runs only when it runs, and the parser is built from torch-free
modules: the robot install (no simulator) has `croprl replay`, and the other commands there exit
with one line naming the extra to install.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from croprl.extras import install_hint, missing_extra
from croprl.learn import presets


def _scan(args) -> int:
    import numpy as np

    from croprl.deploy.atomic import atomic_write, check_writable
    from croprl.sim.scan import check_image_path, check_pcd_path, check_rings, draw_scan, take_scan, write_pcd

    check_rings(args.rings)
    out = Path(args.out)
    if out.suffix != ".npz":  # NumPy's own rule for a savez path, kept now that it writes to a handle
        out = out.with_name(out.name + ".npz")
    png = (out.with_suffix(".png") if args.png == "auto" else Path(args.png)) if args.png else None
    check_writable(out, "--out")  # before the scan: a result that cannot be saved is not worth casting
    if png is not None:
        check_writable(check_image_path(png, "--png"), "--png")
    pcd = check_writable(check_pcd_path(args.pcd), "--pcd") if args.pcd else None
    scan = take_scan(
        world_name=args.world,
        noise_free=args.noise_free,
        x=args.x,
        y=args.y,
        yaw=args.yaw,
        seed=args.seed,
        rings=args.rings,
        amplitude=args.amplitude,
        frequency=args.frequency,
        row_spacing=args.row_spacing,
        plant_spacing=args.plant_spacing,
    )
    with atomic_write(out) as handle:
        np.savez_compressed(handle, **scan)
    hits = int(np.isfinite(scan["points"][:, 0]).sum())
    print(
        f"wrote {out}: {hits} of {len(scan['points'])} rays hit ({len(scan['rings'])} rings: {args.rings}), "
        f"{len(scan['plants'])} plants and {len(scan['leaves'])} leaves in range, "
        f"row map occupancy {scan['row_map'].mean():.3f}"
    )
    if pcd is not None:
        write_pcd(scan, pcd)
        print(f"wrote {pcd}: {hits} returns in the sensor frame (x y z intensity ring), for croprl replay")
    if png is not None:
        draw_scan(scan, png)
        print(f"wrote {png}")
    return 0


def _bench(args) -> int:
    from croprl.learn.bench import run

    sizes = tuple(int(s) for s in args.envs.split(","))
    from croprl.sim.device import check_device
    from croprl.world.sensors import SENSOR_MODELS

    try:
        check_device(args.device)
    except ValueError as error:
        print(f"croprl bench: error: {error}", file=sys.stderr)
        return 2
    if args.sensor not in SENSOR_MODELS:
        print(f"croprl bench: error: --sensor must be one of {', '.join(SENSOR_MODELS)}, got {args.sensor!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    run(sizes=sizes, as_json=args.json, steps=args.steps, peer_envs=args.peer_envs, device=args.device,
        update_steps=args.update_steps, sensor=args.sensor)
    return 0


def _train(args) -> int:
    from croprl.learn.train import run

    run(args)
    return 0


def _export(args) -> int:
    from croprl.learn.export import export_policy

    onnx_path, json_path = export_policy(args.policy, args.out)
    print(f"wrote {onnx_path} and {json_path}")
    return 0


def _replay(args) -> int:
    from croprl.deploy.replay import run

    return run(args)


def _eval(args) -> int:
    from croprl.evaluate.sweep import evaluate_from_args

    evaluate_from_args(args)
    return 0


def _report(args) -> int:
    from croprl.report.build import build

    build(args)
    return 0


def _play(args) -> int:
    from croprl.evaluate.play import play

    overrides = {name: getattr(args, name) for name in ("frequency", "amplitude") if getattr(args, name) is not None}
    play(
        args.checkpoint,
        out=args.out,
        world_name=args.world,
        field_overrides=overrides,
        length=args.length,
        seed=args.seed,
        sampled=args.sampled,
    )
    return 0


def _world(args) -> int:
    import yaml

    from croprl.world import load_world

    print(yaml.safe_dump(load_world(args.world).to_dict(), sort_keys=False), end="")
    return 0


def _physics(name: str) -> str:
    """A physics backend's name; `batched`, the old `--engine` value, is the kinematic backend."""
    name = {"batched": "kinematic"}.get(name, name)
    if name not in ("kinematic", "mujoco"):
        raise argparse.ArgumentTypeError(f"{name!r}: choose kinematic or mujoco")
    return name


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="croprl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    scan = sub.add_parser("scan", help="one LiDAR scan from a pose, saved as .npz (and .png)")
    scan.add_argument("--world", choices=("default", "clean"), default="default")
    scan.add_argument("--amplitude", type=float, default=0.20, help="m, A of c(x) = A sin(f x)")
    scan.add_argument("--frequency", type=float, default=1.8, help="rad/m, f of c(x)")
    scan.add_argument("--row-spacing", type=float, default=0.70, help="m")
    scan.add_argument("--plant-spacing", type=float, default=0.25, help="m")
    scan.add_argument("--seed", type=int, default=0, help="field seed (also seeds the sensor noise)")
    scan.add_argument("--x", type=float, default=0.0, help="m, robot x in the world frame")
    scan.add_argument("--y", type=float, default=0.0, help="m, robot y in the world frame")
    scan.add_argument("--yaw", type=float, default=0.0, help="rad, robot heading in the world frame")
    scan.add_argument("--noise-free", action="store_true", help="no range noise or dropout (leaves stay)")
    scan.add_argument(
        "--rings",
        default="all",
        metavar="{all,band}",  # checked by the scan, so that a wrong value is one line naming it
        help="all: every channel of the world's LiDAR, a whole revolution, as the robot's sensor sends it "
        "(default); band: the row map's channels only. The row map is the band's either way",
    )
    scan.add_argument("--out", default="scan.npz", help="output .npz path")
    scan.add_argument("--pcd", default=None, help="also write the scan as a .pcd that croprl replay drives on")
    scan.add_argument(
        "--png",
        nargs="?",
        const="auto",
        default=None,
        help="also draw the scan and its row map (default path: OUT with .png)",
    )
    scan.set_defaults(run=_scan)

    bench = sub.add_parser("bench", help="env steps/s and Embree's scan rate, in one run")
    bench.add_argument("--json", action="store_true", help="print the results as one JSON object on the last line")
    bench.add_argument("--envs", default="256,1024,4096", help="comma-separated environment counts")
    bench.add_argument(
        "--steps", type=int, default=None, help="timed steps per timing (default: about 41k env steps, at most 60)"
    )
    bench.add_argument("--device", default="cpu", help="where the env steps: cpu, cuda or cuda:N (Embree: the CPU)")
    bench.add_argument("--peer-envs", type=int, default=1024, help="scans Embree casts for the ratio")
    bench.add_argument("--update-steps", type=int, default=20, help="PPO update steps timed per thread count")
    bench.add_argument(
        "--sensor", default="vlp-16", help="the default world's LiDAR, a built-in (world.sensors): vlp-16, os1-128, ..."
    )
    bench.set_defaults(run=_bench)

    train = sub.add_parser("train", help="train a policy with rsl-rl PPO (default preset: cpu)")
    presets.add_arguments(train)
    train.set_defaults(run=_train)

    evaluate = sub.add_parser("eval", help="the paper's Table 3 sweep for a policy or a built-in controller")
    who = evaluate.add_mutually_exclusive_group(required=True)
    who.add_argument(
        "--policy", metavar="RUN_OR_CHECKPOINT",
        help="a croprl run directory or checkpoint, or a plain rsl-rl model_<it>.pt (with --world)",
    )
    who.add_argument("--controller", help="a built-in controller: geometric, or oracle (privileged, not deployable)")
    evaluate.add_argument(
        "--fields", default="table3", help="'table3' (default) or 'f=2.0,A=0.2; row_spacing=0.8; ...'"
    )
    evaluate.add_argument("--trials", type=int, default=15, help="trials per field")
    evaluate.add_argument("--length", type=float, default=100.0, help="m, row length")
    evaluate.add_argument("--seed", type=int, default=0, help="draws every trial's field seed and start")
    evaluate.add_argument("--world", help="a built-in world (default, clean, rough, robust) or a world file (.yaml); "
                          "default: the policy's own world, as its checkpoint saved it (a plain rsl-rl "
                          "checkpoint has none: there --world is needed)")
    evaluate.add_argument(
        "--actions",
        choices=("both", "sampled", "deterministic"),
        default="both",
        help="a policy's actions: sampled from its Gaussian (as the paper) and/or its mean",
    )
    evaluate.add_argument(
        "--physics", "--engine", dest="physics", type=_physics, default="kinematic", metavar="{kinematic,mujoco}",
        help="the physics backend: croprl's kinematic model or MuJoCo's multibody (--engine, and its 'batched', "
        "are the old names)",
    )
    evaluate.add_argument("--device", default="cpu")
    evaluate.add_argument("--out", help="output directory (default: eval/<name>-<world>-<physics>)")
    evaluate.set_defaults(run=_eval)

    report = sub.add_parser("report", help="the paper's experiments as report/REPORT.md with its figures")
    report.add_argument("--policy", default="report/policy.pt", help="the policy reported (a croprl checkpoint)")
    report.add_argument(
        "--no-history-policy", default="report/policy_no_history.pt", help="the tau = 1 ablation's policy"
    )
    report.add_argument(
        "--robust-policy", default="report/policy_robust.pt", help="the robust preset's policy (left out if missing)"
    )
    report.add_argument(
        "--logs",
        default="report/logs",
        help="TensorBoard runs of the three settings: LOGS/<setting>/ for setting in baseline, no-history, "
        "no-downsampling; and LOGS/robust/, the robust preset's run",
    )
    report.add_argument("--out", default="report", help="output directory")
    report.add_argument("--trials", type=int, default=15)
    report.add_argument("--length", type=float, default=100.0, help="m")
    report.add_argument("--seed", type=int, default=0)
    report.add_argument("--mujoco", action="store_true", help="also run the sweep in MuJoCo (croprl[mujoco])")
    report.set_defaults(run=_report)

    export = sub.add_parser("export", help="a trained policy as policy.onnx + policy.json, for croprl.deploy")
    export.add_argument("policy", help="run directory or checkpoint (.pt)")
    export.add_argument("--out", default=None, help="output directory (default: the run's directory)")
    export.set_defaults(run=_export)

    replay = sub.add_parser("replay", help="run an exported policy over a rosbag2 or .pcd recording")
    replay.add_argument("recording", help="rosbag2 directory, .db3/.mcap file, .pcd file or directory of .pcd")
    replay.add_argument("--policy", required=True, help="policy.onnx (its policy.json beside it) or their directory")
    replay.add_argument("--topic", default=None, help="PointCloud2 topic (default: the recording's only one)")
    replay.add_argument(
        "--row-spacing", type=float, default=None,
        help="m, the field's row spacing: needed by a policy whose row map is in units of it",
    )
    replay.add_argument("--out", default=None, help="output prefix: PREFIX.csv, PREFIX.gif (default: RECORDING-replay)")
    replay.add_argument("--gif-frames", type=int, default=150, help="at most this many frames in the GIF")
    replay.add_argument("--no-gif", action="store_true", help="write the CSV only (the GIF needs matplotlib)")
    replay.set_defaults(run=_replay)

    play = sub.add_parser("play", help="one evaluation episode of a trained policy, rendered as a GIF")
    play.add_argument("checkpoint", help="run directory or checkpoint (.pt)")
    play.add_argument("--out", default="play.gif", help="output GIF path")
    play.add_argument("--length", type=float, default=20.0, help="m, row length of the episode (at most 100)")
    play.add_argument("--seed", type=int, default=0, help="field, start and action-noise seed")
    play.add_argument("--sampled", action="store_true", help="sample actions from the policy (default: its mean)")
    play.add_argument("--world", default=None, help="a built-in world or a .yaml world file (default: the run's own)")
    play.add_argument("--frequency", type=float, default=None, help="rad/m, f of c(x) (default: the run's field)")
    play.add_argument("--amplitude", type=float, default=None, help="m, A of c(x) (default: the run's field)")
    play.set_defaults(run=_play)

    world = sub.add_parser("world", help="a world's whole config tree as YAML: a start for your own world file")
    world.add_argument(
        "world", nargs="?", default="default", help="a built-in world (default, clean, rough, robust) or a .yaml file"
    )
    world.set_defaults(run=_world)
    return parser


def _destination(args) -> str | None:
    """Where the command writes: named for an OSError that names no file (a bare write() on a full disk)."""
    return next((getattr(args, name) for name in ("out", "resume", "runs_dir") if getattr(args, name, None)), None)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    # first: a CheckpointWriteError is a ValueError too, and this is its line
    except OSError as error:  # a full or read-only disk, a vanished directory: which path, and why
        from croprl.deploy.atomic import failure_line

        print(f"croprl {args.command}: error: {failure_line(error, _destination(args))}", file=sys.stderr)
        return 2
    except ValueError as error:  # includes CheckpointError
        print(f"croprl {args.command}: error: {error}", file=sys.stderr)
        return 2
    except ImportError as error:  # a robot install has no simulator: say which extra brings the command
        extra = missing_extra(error)
        if extra is None:
            raise
        print(install_hint(args.command, extra), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
