"""The Python half of scripts/gpu_check.sh: what the machine is, one collective on NCCL (or gloo), and
the one JSON file that every step's figures go into.

    python scripts/gpu_check.py device                                   # Python, PyTorch, CUDA, GPUs
    torchrun --standalone --nproc_per_node=1 scripts/gpu_check.py collective --backend nccl --device cuda
    python scripts/gpu_check.py summarize WORK_DIR OUT.json --mode cuda  # the steps' files -> one JSON

The shell script runs each step under its own `timeout` and appends one line to WORK_DIR/steps.tsv
(name, exit status, start in s since the epoch, wall s, limit s, how it was set up or why it was
skipped, the command); each step's stdout and stderr are WORK_DIR/logs/NAME.out and NAME.err.
`summarize` reads them, the training runs' TensorBoard events and config.yaml, and writes one JSON:
a failed step says why (the last lines of its stderr) and the others still report.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

TIMED_OUT = (124, 137)  # `timeout`'s exit status, and a SIGKILL after its grace period
ERROR_LINES = 6  # of a failed step's stderr, kept in the JSON when no line of it names the error
CAUSE = re.compile(r"\b\w*(Error|Exception)\b(: |$)|\berror: |^E   |^FAILED ")  # Python's, croprl's, pytest's


# ----------------------------------------------------------------------------------------------
# device: the machine
# ----------------------------------------------------------------------------------------------


def device_info() -> dict:
    import torch

    info = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_cuda": torch.version.cuda,
        "cuda_available": torch.cuda.is_available(),
        "cpus": os.cpu_count(),
        "gpus": [],
        "nccl": None,
        "driver": None,
        "packages": {},  # what the steps ran on: a GPU image's own versions may differ from constraints.txt
    }
    for name in ("numpy", "numba", "rsl-rl-lib", "tensordict", "tensorboard", "embreex"):
        try:
            info["packages"][name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            info["packages"][name] = None
    if info["cuda_available"]:
        for index in range(torch.cuda.device_count()):
            props = torch.cuda.get_device_properties(index)
            info["gpus"].append(
                {"name": props.name, "memory_mib": props.total_memory // 2**20,
                 "capability": f"{props.major}.{props.minor}"}
            )
        try:
            info["nccl"] = ".".join(str(part) for part in torch.cuda.nccl.version())
        except (AttributeError, RuntimeError):
            pass
        try:
            query = ["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"]
            info["driver"] = subprocess.run(query, capture_output=True, text=True, timeout=20).stdout.split()[0]
        except (OSError, IndexError, subprocess.SubprocessError):
            pass
    return info


# ----------------------------------------------------------------------------------------------
# collective: one all-reduce and one broadcast on the backend croprl's multi-process training uses
# ----------------------------------------------------------------------------------------------


def collective(backend: str, device: str) -> int:
    """Under torchrun: an all-reduce and a broadcast across its processes, one GPU each on CUDA.

    croprl's training under `torchrun --nproc_per_node=1` runs as one process (rsl-rl opens a process
    group only at WORLD_SIZE > 1), so on a one-GPU machine this is where NCCL itself is exercised."""
    import torch
    import torch.distributed as dist

    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    dev = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if device == "cuda" else "cpu")
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    start = time.perf_counter()
    dist.init_process_group(backend=backend)
    total = torch.full((1 << 22,), float(rank + 1), device=dev)  # 16 MB of float32
    dist.all_reduce(total)
    shared = torch.arange(8, dtype=torch.float32, device=dev) if rank == 0 else torch.zeros(8, device=dev)
    dist.broadcast(shared, src=0)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    first_s = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(10):
        dist.all_reduce(total)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    repeat_ms = 1000 * (time.perf_counter() - start) / 10
    expected = world * (world + 1) / 2 * world**10  # the first sum, then ten more sums of world copies
    ok = bool((total == expected).all()) and torch.equal(shared.cpu(), torch.arange(8, dtype=torch.float32))
    if rank == 0:
        result = {
            "backend": dist.get_backend(),
            "world_size": world,
            "device": str(dev),
            "correct": ok,
            "first_collective_s": round(first_s, 3),  # the process group's set-up included
            "all_reduce_16mb_ms": round(repeat_ms, 3),
        }
        print(json.dumps(result), flush=True)
    dist.destroy_process_group()
    return 0 if ok else 1


# ----------------------------------------------------------------------------------------------
# summarize: every step's files -> one JSON
# ----------------------------------------------------------------------------------------------


def read_steps(work: Path) -> dict[str, dict]:
    steps = {}
    path = work / "steps.tsv"
    for line in path.read_text().splitlines() if path.is_file() else []:
        name, rc, started, wall, limit, note, command = line.split("\t", 6)
        steps[name] = {
            "rc": int(rc) if rc.lstrip("-").isdigit() else None,
            "started": float(started),
            "wall_s": float(wall),
            "limit_s": float(limit),
            "note": note or None,
            "command": command,
        }
    return steps


def text(path: Path) -> str:
    return path.read_text(errors="replace") if path.is_file() else ""


def tail(path: Path, lines: int = ERROR_LINES) -> str | None:
    kept = [line for line in text(path).splitlines() if line.strip()]
    return "\n".join(kept[-lines:]) or None


def last_json_line(path: Path) -> dict | None:
    """The last line of a file that is one JSON object (what `croprl bench --json` ends with)."""
    for line in reversed(text(path).splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                return None
    return None


def finite(value):
    """NaN and infinities as null: the JSON stays strict (bench's ratio is NaN without its 1024 envs)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: finite(v) for key, v in value.items()}
    if isinstance(value, list):
        return [finite(v) for v in value]
    return value


def base_record(work: Path, name: str, step: dict | None) -> dict:
    """status, rc, wall_s, limit_s, command and (failed) error of one step, as steps.tsv recorded it."""
    if step is None:
        return {"status": "not run", "error": "the script stopped before this step"}
    record = {key: step[key] for key in ("rc", "wall_s", "limit_s", "command")}
    if step["rc"] is None:
        record.update(status="skipped", error=None, reason=step["note"])
        return record
    if step["rc"] == 0:
        record.update(status="ok", error=None)
    elif step["rc"] in TIMED_OUT:
        record.update(status="timed out", error=f"stopped at its {step['limit_s']:.0f} s limit")
    else:
        record.update(status="failed", error=failure(work, name, step["rc"]))
    return record


def failure(work: Path, name: str, rc: int) -> str:
    """Why a step failed: the last line of its output that names an error (a worker's, under torchrun,
    not torchrun's own summary), else the end of its stderr, else of its stdout."""
    err, out = work / "logs" / f"{name}.err", work / "logs" / f"{name}.out"
    lines = text(err).splitlines() + text(out).splitlines()
    causes = [line.strip() for line in lines if CAUSE.search(line) and "ChildFailedError" not in line]
    return causes[-1] if causes else tail(err) or tail(out) or f"exit status {rc}"


def junit_tests(path: Path) -> dict:
    """{"passed"|"failed"|"skipped": [test ids]} from pytest's --junitxml file."""
    out = {"passed": [], "failed": [], "skipped": []}
    try:
        cases = list(ET.parse(path).getroot().iter("testcase")) if path.is_file() else []
    except ET.ParseError:  # pytest killed while writing it
        cases = []
    for case in cases:
        test = f"{case.get('classname', '')}::{case.get('name', '')}"
        if case.find("failure") is not None or case.find("error") is not None:
            out["failed"].append(test)
        elif case.find("skipped") is not None:
            out["skipped"].append(test)
        else:
            out["passed"].append(test)
    return out


def run_dir(work: Path, name: str) -> Path | None:
    runs = sorted((work / "runs").glob(f"{name}-*"))
    return runs[-1] if runs else None


def scalars_with_times(run: Path) -> dict[str, list[tuple[int, float, float]]]:
    """{tag: [(step, value, wall time s since the epoch)]} from a run's TensorBoard events."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value, e.wall_time) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def read_training(run: Path | None, launched: float) -> dict:
    """training_figures, or what kept the run from being read: one step's figures never cost the JSON."""
    try:
        return training_figures(run, launched)
    except Exception as error:  # a half-written run of a killed step, whatever that breaks
        return {"run_dir": str(run) if run else None, "iterations": 0, "error": f"could not read the run: {error!r}"}


def training_figures(run: Path | None, launched: float) -> dict:
    """Iterations, env steps, throughput and the periodic evaluations of a run, their times counted
    from the step's launch (process start, CUDA and the env's set-up included, as croprl.learn.quality
    counts); and when the training field's evaluation first succeeded in every trial."""
    if run is None or not any(run.glob("events.out.tfevents*")):
        return {"run_dir": str(run) if run else None, "iterations": 0}
    import yaml

    cfg = yaml.safe_load((run / "config.yaml").read_text())
    tags = scalars_with_times(run)
    env_steps = tags.get("Perf/total_env_steps", [])
    fps = [value for _, value, _ in tags.get("Perf/total_fps", [])]
    trials = int(cfg["eval"]["trials"])
    at_step = {tag: {step: value for step, value, _ in events} for tag, events in tags.items()}
    evals = []
    for step, _, wall in tags.get("Eval/sampled_success", []):  # successes out of `trials`, and mean distances
        row = {"iteration": step + 1, "at_s": round(wall - launched, 1)}
        for mode in ("sampled", "deterministic"):
            success, distance = at_step.get(f"Eval/{mode}_success", {}), at_step.get(f"Eval/{mode}_distance", {})
            row[mode] = round(success[step] * trials) if step in success else None
            row[f"{mode}_distance_m"] = round(distance[step], 2) if step in distance else None
        evals.append(row)
    first_all = {}
    for mode in ("sampled", "deterministic"):
        hit = next((row for row in evals if row[mode] == trials), None)
        first_all[mode] = {"at_s": hit["at_s"], "iteration": hit["iteration"]} if hit else None
    return {
        "run_dir": str(run),
        "world": cfg["world"]["name"],
        "preset": cfg["preset"],
        "device": cfg["device"],
        "num_envs": cfg["env"]["num_envs"],
        "iterations_configured": cfg["iterations"],
        "iterations": (env_steps[-1][0] + 1) if env_steps else 0,
        "env_steps": int(env_steps[-1][1]) if env_steps else 0,
        "last_logged_at_s": round(env_steps[-1][2] - launched, 1) if env_steps else None,
        "median_env_steps_per_s": round(statistics.median(fps), 1) if fps else None,
        "eval": {"trials": trials, "length_m": cfg["eval"]["length"], "interval": cfg["eval"]["interval"]},
        # the training field's periodic evaluation, every trial a success: trials/trials ("15/15")
        "first_all_successes": first_all,
        "evals": evals,
    }


def summarize(work: Path, out: Path, mode: str, budget_s: float, started: float) -> dict:
    steps = read_steps(work)
    report = {
        "check": "croprl scripts/gpu_check.sh",
        "mode": mode,
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        "wall_s": round(time.time() - started, 1),
        "budget_s": budget_s,
        "world": "default",  # every step runs in croprl's default world (the training's: see steps.train.world)
        "git_commit": git_commit(),
        "device": None,
        "steps": {},
    }
    device_file = work / "device.json"
    if device_file.is_file():
        report["device"] = device = json.loads(device_file.read_text())
        device["torch_pinned"] = pinned = torch_pin()
        device["torch_matches_pin"] = pinned is not None and device["torch"].split("+")[0] == pinned

    setup = report["steps"]["setup"] = base_record(work, "setup", steps.get("setup"))
    if steps.get("setup"):
        setup["how"] = steps["setup"]["note"]
    cuda = mode == "cuda"

    tests = report["steps"]["tests"] = base_record(work, "tests", steps.get("tests"))
    if steps.get("tests") and steps["tests"]["rc"] is not None:
        tests.update(junit_tests(work / "tests.xml"))
        skipped_cuda = [test for test in tests["skipped"] if "cuda" in test]
        if cuda and skipped_cuda and tests["status"] == "ok":
            tests.update(status="failed", error=f"CUDA tests skipped on a CUDA machine: {', '.join(skipped_cuda)}")
        if tests["status"] == "ok" and not tests["passed"] and cuda:
            tests.update(status="failed", error="no test ran")

    bench = report["steps"]["bench"] = base_record(work, "bench", steps.get("bench"))
    if steps.get("bench") and steps["bench"]["rc"] is not None:
        bench["result"] = last_json_line(work / "logs" / "bench.out")
        if bench["status"] == "ok" and bench["result"] is None:
            bench.update(status="failed", error="croprl bench printed no JSON line")

    collective_step = report["steps"]["collective"] = base_record(work, "collective", steps.get("collective"))
    if steps.get("collective") and steps["collective"]["rc"] is not None:
        collective_step["result"] = last_json_line(work / "logs" / "collective.out")

    torchrun = report["steps"]["torchrun"] = base_record(work, "torchrun", steps.get("torchrun"))
    if steps.get("torchrun") and steps["torchrun"]["rc"] is not None:
        log = text(work / "logs" / "torchrun.out") + text(work / "logs" / "torchrun.err")
        distributed = "Synchronizing parameters for rank" in log  # rsl-rl prints it once its process group is up
        nccl = "NCCL version" in log  # NCCL_DEBUG=VERSION: NCCL prints it when its first communicator starts
        torchrun["process_group"] = ("nccl" if nccl else "gloo") if distributed else None
        if not distributed:
            torchrun["note"] = "one process: rsl-rl opens no process group at WORLD_SIZE 1 (see steps.collective)"
        torchrun["training"] = read_training(run_dir(work, "torchrun"), steps["torchrun"]["started"])

    train = report["steps"]["train"] = base_record(work, "train", steps.get("train"))
    if steps.get("train") and steps["train"]["rc"] is not None:
        figures = read_training(run_dir(work, "train"), steps["train"]["started"])
        train["training"] = figures
        if steps["train"]["rc"] in TIMED_OUT:  # the time limit is how this step ends, not a failure
            train.update(status="ok", error=None, stopped="at the time limit")
        elif steps["train"]["rc"] == 0:
            train["stopped"] = "finished its iterations"
        if train["status"] == "ok" and figures["iterations"] == 0:
            train.update(status="failed", error=tail(work / "logs" / "train.err") or "no iteration was logged")

    report["failed"] = [name for name, step in report["steps"].items() if step["status"] in ("failed", "timed out")]
    report = finite(report)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    return report


def torch_pin(constraints: Path = Path(__file__).parents[1] / "constraints.txt") -> str | None:
    """The torch version constraints.txt pins (torch==X)."""
    for line in text(constraints).splitlines():
        if line.replace(" ", "").startswith("torch=="):
            return line.split("==", 1)[1].split("#")[0].strip()
    return None


def git_commit() -> str | None:
    try:
        done = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("device", help="JSON: Python, PyTorch and its CUDA, the GPUs, NCCL, the driver")
    coll = sub.add_parser("collective", help="under torchrun: an all-reduce and a broadcast")
    coll.add_argument("--backend", choices=("nccl", "gloo"), required=True)
    coll.add_argument("--device", choices=("cuda", "cpu"), required=True)
    summary = sub.add_parser("summarize", help="every step's files -> one JSON")
    summary.add_argument("work", type=Path)
    summary.add_argument("out", type=Path)
    summary.add_argument("--mode", choices=("cuda", "cpu"), required=True)
    summary.add_argument("--budget-s", type=float, required=True)
    summary.add_argument("--started", type=float, required=True, help="the check's start, s since the epoch")
    args = parser.parse_args(argv)
    if args.command == "device":
        print(json.dumps(device_info()))
        return 0
    if args.command == "collective":
        return collective(args.backend, args.device)
    report = summarize(args.work, args.out, args.mode, args.budget_s, args.started)
    for name, step in report["steps"].items():
        print(f"  {name:10s} {step['status']}" + (f": {step['error'].splitlines()[-1]}" if step.get("error") else ""))
    return 1 if report["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
