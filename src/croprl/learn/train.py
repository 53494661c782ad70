"""Training: rsl-rl PPO on CropRowEnv, judged by periodic evaluation, with atomic checkpoints.
The loop is rsl-rl's OnPolicyRunner's (croprl.learn.runner extends it); this module is the command line.

    croprl train [--preset cpu] [--num-envs N] [--iterations N] [--seed S] ...
    croprl train --resume runs/cpu-20261213-120000
    torchrun --nproc_per_node=2 -m croprl.learn.train --preset cpu     # multi-process (gloo on CPU, NCCL on CUDA)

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

from croprl.deploy.atomic import write_text
from croprl.evaluate.protocol import evaluate
from croprl.learn import presets
from croprl.learn.runner import CropRowRunner
from croprl.policy.checkpoint import CheckpointError, load_checkpoint
from croprl.policy.controller import PolicyController
from croprl.policy.run_config import observation_size, upgrade_config, world_of
from croprl.sim.device import check_device
from croprl.sim.threads import UpdateThreads
from croprl.yaml_io import load_yaml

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
        overrides[key] = load_yaml(text, f"--set {key}")
    return presets.resolve(args.preset, overrides, world=args.world)


def run(args) -> Path | None:
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    resume_from = None
    if args.resume:
        run_dir = Path(args.resume)
        cfg, resume_from = resume_config(run_dir, args, record=rank == 0)
    else:
        if args.allow_config_change:
            raise ValueError("--allow-config-change is for --resume (it accepts an edited config.yaml)")
        cfg = config_from_args(args)
        name = args.name or cfg["preset"]
        run_dir = Path(args.runs_dir) / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    check_device(cfg["device"])
    if rank == 0:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))  # whole or the old one kept
        threads = UpdateThreads.for_run(cfg).describe()
        print(
            f"croprl train: preset {cfg['preset']}, {cfg['world']['name']} world, {cfg['env']['num_envs']} envs "
            f"x {world_size} process(es), {cfg['iterations']} iterations, {threads} -> {run_dir}",
            flush=True,
        )
    runner = CropRowRunner(cfg, run_dir if rank == 0 else None)
    if resume_from is not None:
        runner.load(resume_from)
        print(f"resumed at iteration {runner.iterations_done}", flush=True) if rank == 0 else None
    runner.learn_until(cfg["iterations"])
    runner.save_policy()
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    if rank == 0 and cfg.get("final_eval", {}).get("trials", 0) > 0:
        final_report(runner, run_dir)
    return run_dir if rank == 0 else None


def resume_config(run_dir: Path, args, record: bool = True) -> tuple[dict, Path]:
    """The config a resumed run goes on with, and the checkpoint it goes on from.

    config.yaml is what the user may have edited; the checkpoint's own copy is what its weights and
    optimizer state were trained with. An edit that changes the networks' shapes is refused (the
    weights would not fit); any other difference (the world, the seed, another preset's or world's
    checkpoint copied in) is refused with the difference unless --allow-config-change accepts it, and
    then it is recorded in the run's config_changes.yaml: a run's config.yaml must not be a lie."""
    config_path = run_dir / "config.yaml"
    if not config_path.is_file():
        raise ValueError(f"--resume {run_dir}: no config.yaml there (is it a croprl run directory?)")
    saved = load_yaml(config_path.read_text(), f"--resume {run_dir}: config.yaml")
    if not isinstance(saved, dict):
        raise ValueError(f"--resume {run_dir}: config.yaml holds no config mapping")
    cfg = upgrade_config(saved, str(config_path))
    ignored = [flag for flag in ("num_envs", "seed", "world", "amplitude", "frequency", "device", "name")
               if getattr(args, flag, None) is not None] + (["set"] if args.set else [])
    if ignored:
        # a resumed run is the run it was: changing it halfway would make its config.yaml a lie
        flags = ", ".join("--" + flag.replace("_", "-") for flag in ignored)
        raise ValueError(f"--resume continues a run as it was configured; drop {flags}")
    cfg.setdefault("checkpoint_seconds", 120.0)  # runs saved before it existed
    cfg.setdefault("torch_threads", 2)  # runs saved before "auto": they trained at 2
    try:
        presets.validate(cfg)
    except (KeyError, TypeError) as error:
        raise ValueError(f"--resume {run_dir}: config.yaml is not a croprl training config ({error!r})") from None

    checkpoints = run_dir / "checkpoints"
    latest, best = checkpoints / "latest.pt", checkpoints / "best.pt"
    if not latest.is_file() and best.is_file():
        # best.pt holds the full training state too: a run killed before its newest save goes on
        print(f"croprl train: {latest} is missing; resuming from {best}", flush=True) if record else None
        latest = best
    if not latest.is_file():
        raise ValueError(f"--resume {run_dir}: no checkpoints/latest.pt or best.pt to resume from")
    payload = load_checkpoint(latest)
    trained = payload.get("config")
    if not isinstance(trained, dict) and record:
        print(f"croprl train: warning: {latest} carries no config; config.yaml is not checked against it", flush=True)
    if isinstance(trained, dict):
        trained = upgrade_config(trained, str(latest))
        trained.setdefault("checkpoint_seconds", 120.0)
        trained.setdefault("torch_threads", 2)
        # torch_threads changes how fast, not what a run learns (croprl.sim.threads)
        changes = config_changes(trained, cfg, ignore=("iterations", "torch_threads"))
        shapes = shape_changes(trained, cfg)
        if shapes:
            raise ValueError(
                f"--resume {run_dir}: config.yaml changes the networks' shapes from those {latest.name} was "
                f"trained with ({shapes}); its weights cannot be loaded: start a new run"
            )
        if changes and not args.allow_config_change:
            raise ValueError(
                f"--resume {run_dir}: config.yaml differs from the config {latest.name} was trained with: "
                f"{describe_changes(changes)}; undo the edit, or resume with --allow-config-change to train on "
                "with it (recorded in config_changes.yaml)"
            )
        if changes and record:
            record_config_changes(run_dir, latest, int(payload.get("iteration", 0)), changes)
            print(f"croprl train: resuming with a changed config: {describe_changes(changes)}", flush=True)
    if args.iterations is not None:
        cfg["iterations"] = args.iterations
    return cfg, latest


def config_changes(before: dict, after: dict, ignore: tuple[str, ...] = (), prefix: str = "") -> dict:
    """{dotted key: (before, after)} for every value that differs (a key only one side has included)."""
    out = {}
    for key in sorted(set(before) | set(after), key=str):
        dotted = f"{prefix}{key}"
        if dotted in ignore:
            continue
        old, new = before.get(key, "<absent>"), after.get(key, "<absent>")
        if isinstance(old, dict) and isinstance(new, dict):
            out.update(config_changes(old, new, ignore, f"{dotted}."))
        elif old != new:
            out[dotted] = (old, new)
    return out


def shape_changes(before: dict, after: dict) -> str:
    """What of the actor's and critic's shapes differs between two configs ("" when they fit)."""
    differ = []
    for name, read in (
        ("the actor's input size", observation_size),
        ("actor.hidden_dims", lambda c: list(c["actor"]["hidden_dims"])),
        ("critic.hidden_dims", lambda c: list(c["critic"]["hidden_dims"])),
        ("critic.observation", lambda c: c["critic"]["observation"]),
        # a normalizer's statistics and RND's networks are weights too
        ("actor.obs_normalization", lambda c: bool(c["actor"].get("obs_normalization", False))),
        ("critic.obs_normalization", lambda c: bool(c["critic"].get("obs_normalization", False))),
        ("algorithm.rnd_cfg's networks", _rnd_shapes),
    ):
        old, new = read(before), read(after)
        if old != new:
            differ.append(f"{name} {old} -> {new}")
    return ", ".join(differ)


def _rnd_shapes(cfg: dict):
    rnd = cfg["algorithm"].get("rnd_cfg")
    if rnd is None:
        return None
    keys = ("num_outputs", "predictor_hidden_dims", "target_hidden_dims", "state_normalization", "reward_normalization")
    return {key: rnd.get(key) for key in keys}


def describe_changes(changes: dict, most: int = 6) -> str:
    shown = [f"{key} {old!r} -> {new!r}" for key, (old, new) in list(changes.items())[:most]]
    more = len(changes) - most
    return ", ".join(shown) + (f" and {more} more" if more > 0 else "")


def record_config_changes(run_dir: Path, checkpoint: Path, iteration: int, changes: dict) -> None:
    """Append this resume's accepted edits to the run's config_changes.yaml (oldest first)."""
    path = run_dir / "config_changes.yaml"
    history = load_yaml(path.read_text(), str(path)) if path.is_file() else []
    history = history if isinstance(history, list) else []
    history.append(
        {
            "resumed_from": str(checkpoint.name),
            "iteration": iteration,
            "at": time.strftime("%Y-%m-%d %H:%M:%S"),
            "changes": {key: {"from": old, "to": new} for key, (old, new) in changes.items()},
        }
    )
    write_text(path, yaml.safe_dump(history, sort_keys=False))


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
                device=cfg["device"],
            )
            s = out["summary"]
            report[f"{name}/{mode}"] = s
            print(
                f"  {name:16s} {mode:13s} {s['success']['mean'] * e['trials']:4.0f}/{e['trials']:<3d} "
                f"{s['distance']['mean']:7.2f} ± {s['distance']['std']:5.2f} {s['rms_lateral']['mean']:16.3f}"
            )
    write_text(run_dir / "final_eval.yaml", yaml.safe_dump(report, sort_keys=False))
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
    except OSError as error:  # a full or read-only disk, as `croprl train` (croprl.cli) reports it
        from croprl.deploy.atomic import failure_line

        print(f"croprl train: error: {failure_line(error, args.resume or args.runs_dir)}", file=sys.stderr)
        return 2
    except (ValueError, CheckpointError) as error:
        print(f"croprl train: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
