"""Training: rsl-rl PPO on CropRowEnv, judged by periodic evaluation, with atomic checkpoints.
The loop is rsl-rl's OnPolicyRunner's (croprl.runner extends it); this module is the command line.

    croprl train [--preset cpu] [--num-envs N] [--iterations N] [--seed S] ...
    croprl train --resume runs/cpu-20261213-120000
    torchrun --nproc_per_node=2 -m croprl.train --preset cpu     # multi-process (gloo on CPU, NCCL on CUDA)

A run directory holds config.yaml (the resolved config), TensorBoard events, checkpoints/latest.pt
(newest), checkpoints/best.pt (best periodic evaluation) and policy.pt (the final actor). Training
episode statistics mislead early on (an exploring policy crashes while its mean action already
drives well), so progress is judged by a periodic evaluation on the training field with deterministic
and sampled actions; selection never looks at the Table 3 test fields.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch
import yaml

from croprl import presets
from croprl.checkpoint import CheckpointError, load_checkpoint
from croprl.controllers.policy import PolicyController
from croprl.evaluation import evaluate
from croprl.run_config import upgrade_config, world_of
from croprl.runner import CropRowRunner

# ----------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------


def config_from_args(args) -> dict:
    overrides = {}
    for flag, key in (
        ("num_envs", "env.num_envs"),
        ("iterations", "iterations"),
        ("seed", "seed"),
        ("device", "device"),
        ("amplitude", "world.field.amplitude"),
        ("frequency", "world.field.frequency"),
    ):
        value = getattr(args, flag)
        if value is not None:
            overrides[key] = value
    for item in args.set:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, text = item.split("=", 1)
        overrides[key] = yaml.safe_load(text)
    return presets.resolve(args.preset, overrides, world=args.world)


def run(args) -> Path | None:
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if args.resume:
        run_dir = Path(args.resume)
        config_path = run_dir / "config.yaml"
        if not config_path.is_file():
            raise ValueError(f"--resume {run_dir}: no config.yaml there (is it a croprl run directory?)")
        try:
            saved = yaml.safe_load(config_path.read_text())
        except yaml.YAMLError as error:
            first = str(error).splitlines()[0]
            raise ValueError(f"--resume {run_dir}: config.yaml is not valid YAML ({first})") from None
        if not isinstance(saved, dict):
            raise ValueError(f"--resume {run_dir}: config.yaml holds no config mapping")
        cfg = upgrade_config(saved, str(config_path))
        ignored = [flag for flag in ("num_envs", "seed", "world", "amplitude", "frequency", "device", "name")
                   if getattr(args, flag, None) is not None] + (["set"] if args.set else [])
        if ignored:
            # a resumed run is the run it was: changing it halfway would make its config.yaml a lie
            flags = ", ".join("--" + flag.replace("_", "-") for flag in ignored)
            raise ValueError(f"--resume continues a run as it was configured; drop {flags}")
        if args.iterations is not None:
            cfg["iterations"] = args.iterations
        cfg.setdefault("checkpoint_seconds", 120.0)  # runs saved before it existed
        try:
            presets.validate(cfg)
        except (KeyError, TypeError) as error:
            raise ValueError(f"--resume {run_dir}: config.yaml is not a croprl training config ({error!r})") from None
    else:
        cfg = config_from_args(args)
        name = args.name or cfg["preset"]
        run_dir = Path(args.runs_dir) / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if str(cfg["device"]).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {cfg['device']}: this PyTorch build sees no CUDA device (use --device cpu)")
    if rank == 0:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        print(
            f"croprl train: preset {cfg['preset']}, {cfg['world']['name']} world, {cfg['env']['num_envs']} envs "
            f"x {world_size} process(es), {cfg['iterations']} iterations -> {run_dir}",
            flush=True,
        )
    runner = CropRowRunner(cfg, run_dir if rank == 0 else None)
    if args.resume:
        checkpoints = run_dir / "checkpoints"
        latest, best = checkpoints / "latest.pt", checkpoints / "best.pt"
        if not latest.is_file() and best.is_file():
            # best.pt holds the full training state too: a run killed before its newest save goes on
            print(f"croprl train: {latest} is missing; resuming from {best}", flush=True) if rank == 0 else None
            latest = best
        if not latest.is_file():
            raise ValueError(f"--resume {run_dir}: no checkpoints/latest.pt or best.pt to resume from")
        runner.load(latest)
        print(f"resumed at iteration {runner.iterations_done}", flush=True) if rank == 0 else None
    runner.learn_until(cfg["iterations"])
    runner.save_policy()
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    if rank == 0 and cfg.get("final_eval", {}).get("trials", 0) > 0:
        final_report(runner, run_dir)
    return run_dir if rank == 0 else None


def final_report(runner: CropRowRunner, run_dir: Path) -> dict:
    """How the best checkpoint drives: SPEC.md's protocol on the straight and the training field."""
    cfg = runner.run_cfg
    best = run_dir / "checkpoints" / "best.pt"
    if best.is_file():
        runner.alg.get_policy().load_state_dict(load_checkpoint(best, cfg["device"])["actor_state_dict"])
    actor = runner.alg.get_policy()
    actor.eval()
    world = world_of(cfg)
    e = cfg["final_eval"]
    fields = {"straight": replace(world.field, amplitude=0.0), "training field": world.field}
    report = {}
    print(f"\nhow it drives ({world.name} world, {e['trials']} trials x {e['length']:.0f} m, best checkpoint):")
    print(f"  {'field':16s} {'actions':13s} {'success':>8s} {'distance (m)':>16s} {'RMS lateral (m)':>16s}")
    for name, field in fields.items():
        for mode in ("sampled", "deterministic"):
            out = evaluate(
                PolicyController.for_run(actor, cfg, sampled=mode == "sampled", seed=1),
                world,
                field,
                trials=e["trials"],
                length=e["length"],
                seed=2024,
                history=cfg["env"]["history"],
                observation=cfg["env"]["observation"],
                device=cfg["device"],
            )
            s = out["summary"]
            report[f"{name}/{mode}"] = s
            print(
                f"  {name:16s} {mode:13s} {s['success']['mean'] * e['trials']:4.0f}/{e['trials']:<3d} "
                f"{s['distance']['mean']:7.2f} ± {s['distance']['std']:5.2f} {s['rms_lateral']['mean']:16.3f}"
            )
    (run_dir / "final_eval.yaml").write_text(yaml.safe_dump(report, sort_keys=False))
    print(f"  (written to {run_dir / 'final_eval.yaml'})")
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="croprl train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    presets.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        run(args)
    except (ValueError, CheckpointError) as error:
        print(f"croprl train: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
