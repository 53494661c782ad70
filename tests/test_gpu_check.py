"""scripts/gpu_check.sh, the CUDA check: its CPU mode end to end, what its JSON says of a training
stopped at its time limit, and its one line on a machine without a GPU."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import torch
import yaml

ROOT = Path(__file__).parents[1]
SCRIPT = ROOT / "scripts" / "gpu_check.sh"
STEPS = ("setup", "tests", "bench", "collective", "torchrun", "train")


def load_helper():
    spec = importlib.util.spec_from_file_location("gpu_check", ROOT / "scripts" / "gpu_check.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def strict_json(path: Path) -> dict:
    def refuse(constant):
        raise ValueError(f"{path} holds {constant}: not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def run_check(tmp_path: Path, *args: str, out_dir: Path | None = None) -> tuple[subprocess.CompletedProcess, Path]:
    """The script on its own work folder; the JSON in `out_dir` as $OUT, or by --json."""
    env = {key: value for key, value in os.environ.items() if key != "OUT"}
    if out_dir is not None:
        env["OUT"], out = str(out_dir), out_dir / "gpu_check.json"
    else:
        out = tmp_path / "gpu_check.json"
        args = (*args, "--json", str(out))
    done = subprocess.run(
        ["bash", str(SCRIPT), *args, "--work", str(tmp_path / "work")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    return done, out


def test_the_cpu_check_runs_every_step_and_writes_one_json(tmp_path):
    """--cpu: every step at tiny sizes on the CPU in .venv (about a minute on 2 idle cores); the JSON
    and one file of every log's end in $OUT, as a GPU machine's $OUT brings them back."""
    if not (ROOT / ".venv" / "bin" / "python").is_file():
        pytest.skip("the check runs in the repository's .venv (make install)")
    done, out = run_check(tmp_path, "--cpu", out_dir=tmp_path / "out")
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1].startswith(f"gpu_check: wrote {out}")
    report = strict_json(out)
    assert report["mode"] == "cpu" and report["world"] == "default" and report["failed"] == []
    assert {name: step["status"] for name, step in report["steps"].items()} == dict.fromkeys(STEPS, "ok")
    assert report["device"]["torch"].startswith("2.13.0")
    steps = report["steps"]
    if not torch.cuda.is_available():  # the CUDA tests are found, and skipped here
        skipped = steps["tests"]["skipped"]  # one CUDA caster test per sensor and tilt, and the rest
        assert len(skipped) >= 2 and all("cuda" in test for test in skipped)
    bench = steps["bench"]["result"]
    assert bench["device"] == "cpu" and bench["env_steps_per_s"]["64"] > 0 and bench["embree_scans_per_s"] > 0
    assert steps["collective"]["result"]["backend"] == "gloo" and steps["collective"]["result"]["correct"]
    assert steps["collective"]["result"]["world_size"] == 2
    assert steps["torchrun"]["process_group"] == "gloo" and steps["torchrun"]["training"]["iterations"] == 1
    train = steps["train"]["training"]
    assert train["world"] == "default" and train["preset"] == "paper" and train["device"] == "cpu"
    assert train["iterations"] == 1 and train["env_steps"] == 16 * 24
    # the evaluation after the last iteration, timed from the step's launch (the script's clock counts whole s)
    assert [row["iteration"] for row in train["evals"]] == [1]
    assert 0 < train["evals"][0]["at_s"] <= steps["train"]["wall_s"] + 1
    assert set(train["first_all_successes"]) == {"sampled", "deterministic"}
    assert sorted(path.name for path in (tmp_path / "out").iterdir()) == ["gpu_check.json", "gpu_check_logs.txt"]
    assert "==> train.out <==" in (tmp_path / "out" / "gpu_check_logs.txt").read_text()


def write_run(run: Path, launched: float, successes: list[tuple[int, float, float]], trials: int = 15) -> None:
    """A training run as croprl writes it: config.yaml and TensorBoard events, the periodic
    evaluations at (iteration index, sampled success fraction, s after launch)."""
    from torch.utils.tensorboard import SummaryWriter

    run.mkdir(parents=True)
    cfg = {"preset": "paper", "device": "cuda", "iterations": 1500, "world": {"name": "default"},
           "env": {"num_envs": 4096}, "eval": {"trials": trials, "length": 30.0, "interval": 10}}
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    writer = SummaryWriter(log_dir=str(run))
    for step, success, at in successes:
        wall = launched + at
        writer.add_scalar("Perf/total_env_steps", (step + 1) * 4096 * 24, step, walltime=wall)
        writer.add_scalar("Perf/total_fps", 2e5, step, walltime=wall)
        writer.add_scalar("Eval/sampled_success", success, step, walltime=wall)
        writer.add_scalar("Eval/deterministic_success", 1.0, step, walltime=wall)
        writer.add_scalar("Eval/sampled_distance", 30.0 * success, step, walltime=wall)
        writer.add_scalar("Eval/deterministic_distance", 30.0, step, walltime=wall)
    writer.close()


def test_a_training_stopped_at_its_time_limit_reports_its_first_15_of_15(tmp_path):
    """`timeout` ends the GPU training (exit status 124): that is the step's normal end. The time to
    15/15 is the first evaluation whose trials all succeeded, counted from the step's launch; a NaN
    in bench's JSON becomes null; a failed step's error is its worker's, not torchrun's summary; a
    step the script never reached says so."""
    helper, work = load_helper(), tmp_path / "work"
    (work / "logs").mkdir(parents=True)
    launched = time.time() - 700
    rows = [
        ("setup", 0, launched - 100, 3, 720, "the existing .venv-gpu", "setup"),
        ("bench", 0, launched - 90, 80, 240, "", "croprl bench --device cuda"),
        ("torchrun", 1, launched - 10, 9, 180, "", "torchrun -m croprl.learn.train"),
        ("train", 124, launched, 600, 600, "", "croprl train --preset paper --device cuda"),
    ]
    (work / "steps.tsv").write_text("".join("\t".join(map(str, row)) + "\n" for row in rows))
    (work / "logs" / "bench.out").write_text('{"device": "cuda", "ratio": NaN, "env_steps_per_s": {"1024": 1.5e5}}\n')
    (work / "logs" / "torchrun.err").write_text(
        "Traceback (most recent call last):\n  ...\nModuleNotFoundError: No module named 'cloudpickle'\n"
        "E1218 torch.distributed.elastic.multiprocessing.errors.ChildFailedError:\n"
        "============================================================\n  exitcode  : 1\n"
    )
    write_run(work / "runs" / "train-20270101-000000", launched,
              [(9, 0.6, 95.0), (19, 14 / 15, 190.0), (29, 1.0, 290.5), (39, 1.0, 380.0)])
    out = tmp_path / "gpu_check.json"
    report = helper.summarize(work, out, "cuda", 720, launched - 100)
    assert strict_json(out) == report
    train = report["steps"]["train"]
    assert train["status"] == "ok" and train["stopped"] == "at the time limit" and train["error"] is None
    figures = train["training"]
    assert figures["first_all_successes"] == {"sampled": {"at_s": 290.5, "iteration": 30},
                                              "deterministic": {"at_s": 95.0, "iteration": 10}}
    assert [row["sampled"] for row in figures["evals"]] == [9, 14, 15, 15]
    assert figures["iterations"] == 40 and figures["env_steps"] == 40 * 4096 * 24 and figures["num_envs"] == 4096
    assert report["steps"]["bench"]["result"]["ratio"] is None
    assert report["steps"]["setup"]["how"] == "the existing .venv-gpu"
    torchrun = report["steps"]["torchrun"]
    assert torchrun["status"] == "failed" and torchrun["error"] == "ModuleNotFoundError: No module named 'cloudpickle'"
    assert torchrun["process_group"] is None and torchrun["training"]["iterations"] == 0
    assert report["steps"]["tests"]["status"] == "not run"
    assert report["failed"] == ["torchrun"]


@pytest.mark.skipif(torch.cuda.is_available(), reason="a machine without a GPU")
def test_without_a_gpu_the_cuda_check_stops_at_setup_with_one_line(tmp_path):
    """Nothing is installed on a machine without a GPU: one error line, and the JSON says why."""
    had_venv = (ROOT / ".venv-gpu").exists()
    done, out = run_check(tmp_path)
    errors = [line for line in done.stderr.splitlines() if line.startswith("gpu_check: error:")]
    assert done.returncode == 1 and len(errors) == 1 and "no NVIDIA GPU" in errors[0], done.stderr
    report = strict_json(out)
    assert report["failed"] == ["setup"] and "no NVIDIA GPU" in report["steps"]["setup"]["error"]
    assert all(report["steps"][name]["status"] == "not run" for name in STEPS[1:])
    assert (ROOT / ".venv-gpu").exists() == had_venv


@pytest.mark.parametrize(
    "args, message",
    [(["--skip", "setup"], "--skip takes"), (["--budget-s", "ten"], "whole seconds"), (["--frobnicate"], "unknown")],
)
def test_a_bad_option_is_one_line(tmp_path, args, message):
    done, _ = run_check(tmp_path, *args)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and message in done.stderr, done.stderr


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck is not installed")
def test_the_script_is_shellcheck_clean():
    done = subprocess.run(["shellcheck", str(SCRIPT)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout
