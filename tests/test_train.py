"""Training: presets, a smoke run with checkpoints and resume, atomic saves, safe loading."""

import argparse
import os
import socket
import subprocess
import sys
from pathlib import Path
from unittest import mock

import pytest
import torch
import yaml

from croprl.cli import main
from croprl.learn import presets
from croprl.policy.checkpoint import FORMAT, CheckpointError, load_checkpoint, save_checkpoint
from croprl.report.curves import read_curves, read_scalars

TINY = [
    "--num-envs",
    "8",
    "--set",
    "num_steps_per_env=8",
    "--set",
    "eval.interval=2",
    "--set",
    "eval.trials=2",
    "--set",
    "eval.length=3.0",
    "--set",
    "actor.hidden_dims=[32]",
    "--set",
    "critic.hidden_dims=[32]",
    "--set",
    "final_eval.trials=2",
    "--set",
    "final_eval.length=3.0",
]


def test_presets_resolve_and_override():
    paper = presets.resolve("paper")
    assert paper["algorithm"]["clip_param"] == 0.2 and paper["algorithm"]["learning_rate"] == 1e-3
    assert paper["algorithm"]["entropy_coef"] == 0.005 and paper["algorithm"]["desired_kl"] == 0.01
    assert paper["actor"]["hidden_dims"] == [512, 256, 128] == paper["critic"]["hidden_dims"]
    assert paper["env"]["num_envs"] == 4096 and paper["env"]["history"] == 3
    assert presets.resolve("no-history")["env"]["history"] == 1
    assert presets.resolve("no-downsampling")["env"]["observation"] == "points"
    cpu = presets.resolve("cpu", {"env.num_envs": 64, "world.field.amplitude": 0.0, "world.robot.lag": 0.08})
    assert cpu["env"]["num_envs"] == 64 and cpu["world"]["field"]["amplitude"] == 0.0
    assert cpu["world"]["field"]["frequency"] == 1.8  # trains on the paper's field, like the paper
    assert cpu["world"]["robot"]["lag"] == 0.08 and cpu["world"]["name"] == "default"
    with pytest.raises(ValueError, match="unknown config key"):
        presets.resolve("cpu", {"env.num_env": 3})
    with pytest.raises(ValueError, match="world.robot.lagg"):
        presets.resolve("cpu", {"world.robot.lagg": 0.1})
    with pytest.raises(ValueError, match="RobotConfig.lag"):
        presets.resolve("cpu", {"world.robot.lag": "abc"})
    with pytest.raises(ValueError, match="unknown preset"):
        presets.resolve("fast")


def test_smoke_run_writes_config_checkpoints_and_resumes(tmp_path):
    assert main(["train", "--iterations", "2", "--runs-dir", str(tmp_path), "--name", "smoke", *TINY]) == 0
    (run_dir,) = tmp_path.iterdir()
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert cfg["env"]["num_envs"] == 8 and cfg["iterations"] == 2 and cfg["preset"] == "cpu"
    latest = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    assert latest["iteration"] == 2 and "actor_state_dict" in latest
    assert (run_dir / "checkpoints" / "best.pt").is_file() and (run_dir / "policy.pt").is_file()
    assert any(p.name.startswith("events.out.tfevents") for p in run_dir.iterdir())
    final = yaml.safe_load((run_dir / "final_eval.yaml").read_text())
    assert set(final) == {
        "straight/sampled",
        "straight/deterministic",
        "training field/sampled",
        "training field/deterministic",
    }
    # rsl-rl's tags against its iteration axis (0-based), croprl's evaluation on the same axis
    scalars = read_scalars(run_dir)
    for tag in ("Train/mean_reward", "Loss/surrogate", "Loss/value", "Loss/entropy", "Policy/mean_std"):
        assert scalars[tag][0] == [0, 1], tag
    assert "Episode/distance" in scalars and "Episode/collisions" in scalars
    assert scalars["Eval/deterministic_distance"][0] == [1] == scalars["Eval/sampled_success"][0]  # after 2 iterations
    # resume continues the iteration count with the same config, and the TensorBoard steps with it
    assert main(["train", "--resume", str(run_dir), "--iterations", "4"]) == 0
    assert load_checkpoint(run_dir / "checkpoints" / "latest.pt")["iteration"] == 4
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["env"]["num_envs"] == 8
    scalars = read_scalars(run_dir)
    assert scalars["Loss/surrogate"][0] == [0, 1, 2, 3] and scalars["Eval/sampled_distance"][0] == [1, 3]
    assert scalars["Perf/total_env_steps"][1] == [64, 128, 192, 256]  # 8 envs x 8 steps an iteration
    curves = read_curves(run_dir)  # what `croprl report` draws: against environment steps
    assert curves["return"][0] == [64, 128, 192, 256] and curves["eval_deterministic_distance"][0] == [128, 256]


def test_a_nan_from_the_env_stops_training():
    """rsl-rl's NaN check is on: a NaN reward is an error at the step that made it, not a NaN policy later."""
    from croprl.learn.runner import CropRowRunner

    cfg = presets.resolve(
        "cpu", {"env.num_envs": 4, "num_steps_per_env": 4, "actor.hidden_dims": [32], "critic.hidden_dims": [32]}
    )
    runner = CropRowRunner(cfg, None)
    step = runner.env.step

    def poisoned(actions):
        obs, rewards, dones, extras = step(actions)
        return obs, torch.full_like(rewards, float("nan")), dones, extras

    runner.env.step = poisoned
    with pytest.raises(ValueError, match="rewards .* NaN"):
        runner.learn_until(1)


def test_interrupted_save_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "latest.pt"
    save_checkpoint({"iteration": 1, "w": torch.ones(3)}, path)
    with mock.patch("torch.save", side_effect=KeyboardInterrupt), pytest.raises(KeyboardInterrupt):
        save_checkpoint({"iteration": 2, "w": torch.zeros(3)}, path)
    assert load_checkpoint(path)["iteration"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["latest.pt"]  # no temporary file left behind


def test_corrupt_or_foreign_checkpoints_are_clear_errors(tmp_path):
    truncated = tmp_path / "truncated.pt"
    save_checkpoint({"iteration": 1, "w": torch.ones(1000)}, truncated)
    truncated.write_bytes(truncated.read_bytes()[:300])
    with pytest.raises(CheckpointError, match="not a readable croprl checkpoint"):
        load_checkpoint(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(CheckpointError, match=FORMAT):
        load_checkpoint(foreign)

    pickled = tmp_path / "pickled.pt"  # an arbitrary pickled object: refused, never built
    torch.save({"format": FORMAT, "x": argparse.Namespace(command="anything")}, pickled)
    with pytest.raises(CheckpointError):
        load_checkpoint(pickled)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_resume_of_a_non_run_is_a_clear_error(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "config.yaml" in capsys.readouterr().err


def free_port() -> int:
    """A loopback port nothing listens on now (a fixed one can still be held by an earlier run)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_gloo_training_keeps_ranks_identical(tmp_path):
    """torchrun --nproc_per_node=2 on CPU: gloo all-reduces keep parameters identical, rank 0 writes."""
    script = tmp_path / "check.py"
    script.write_text(
        "import os, sys, torch\n"
        "from pathlib import Path\n"
        "from croprl.learn.runner import CropRowRunner\n"
        "from croprl.learn import presets\n"
        "rank, world = int(os.environ['RANK']), int(os.environ['WORLD_SIZE'])\n"
        "cfg = presets.resolve('cpu', {'env.num_envs': 8, 'num_steps_per_env': 8, 'eval.interval': 100,\n"
        "    'actor.hidden_dims': [32], 'critic.hidden_dims': [32], 'torch_threads': 1})\n"
        "runner = CropRowRunner(cfg, Path(sys.argv[1]) if rank == 0 else None)\n"
        "assert runner.is_distributed and torch.distributed.get_backend() == 'gloo'\n"
        "runner.learn_until(2)\n"
        "flat = torch.cat([p.detach().flatten() for p in runner.alg.get_policy().parameters()])\n"
        "gathered = [torch.zeros_like(flat) for _ in range(world)]\n"
        "torch.distributed.all_gather(gathered, flat)\n"
        "assert all(torch.equal(gathered[0], g) for g in gathered), 'ranks diverged'\n"
        "runner.save()\n"
        "torch.distributed.destroy_process_group()\n"
        "open(sys.argv[2] + f'/rank{rank}.ok', 'w').close()  # stdout of two ranks interleaves\n"
    )
    out_dir = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node=2",
            f"--master_port={free_port()}",
            str(script),
            str(out_dir),
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert (tmp_path / "rank0.ok").exists() and (tmp_path / "rank1.ok").exists()
    names = sorted(p.name for p in Path(out_dir).iterdir())
    assert len(names) == 3 and names[0] == "checkpoints" and names[1].startswith("events.out")  # one writer
    assert names[2] == "git"  # rsl-rl's record of the source's git state
    assert sorted(p.name for p in (out_dir / "checkpoints").iterdir()) == ["best.pt", "latest.pt"]


@pytest.mark.parametrize(
    "override, message",
    [
        ("algorithm.learning_rate=abc", "algorithm.learning_rate must be a finite number > 0"),
        ("eval.interval=0", "eval.interval must be a whole number >= 1"),
        ("num_steps_per_env=0", "num_steps_per_env must be a whole number >= 1"),
        ("iterations=0", "iterations must be a whole number >= 1"),
        ("actor.hidden_dims=[0]", "actor.hidden_dims"),
        ("critic.observation=truth", "critic.observation"),
        ("field.bogus=1", "unknown config key"),
        ("world.robot.lag=-1", "RobotConfig.lag"),
        ("device=tpu", "device must be cpu"),
    ],
)
def test_a_bad_training_value_is_one_line_naming_it_and_nothing_runs(tmp_path, capsys, override, message):
    assert main(["train", "--runs-dir", str(tmp_path), "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not any(tmp_path.iterdir())  # no run directory was made


def test_resume_refuses_a_broken_config_or_flags_it_would_ignore(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("preset: [unclosed")
    assert main(["train", "--resume", str(run)]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    (run / "config.yaml").write_text("- just\n- a list\n")
    assert main(["train", "--resume", str(run)]) == 2
    assert "no config mapping" in capsys.readouterr().err
    (run / "config.yaml").write_text(yaml.safe_dump(presets.resolve("cpu")))
    assert main(["train", "--resume", str(run), "--seed", "3", "--set", "eval.trials=2"]) == 2
    assert "drop --seed, --set" in capsys.readouterr().err


def test_an_empty_checkpoint_is_a_clear_error_everywhere(tmp_path, capsys):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    for argv in (["eval", "--policy", str(empty)], ["export", str(empty)]):
        assert main(argv) == 2
        assert "is empty (0 bytes)" in capsys.readouterr().err


def test_export_onto_a_file_is_a_clear_error(tmp_path, capsys):
    from croprl.learn.random_policy import small_checkpoint

    checkpoint = small_checkpoint(tmp_path / "policy.pt")
    target = tmp_path / "taken"
    target.write_text("keep me")
    assert main(["export", str(checkpoint), "--out", str(target)]) == 2
    assert "is a file" in capsys.readouterr().err and target.read_text() == "keep me"


def _tiny_config(**changes):
    overrides = {"env.num_envs": 4, "num_steps_per_env": 4, "eval.trials": 1, "eval.length": 2.0,
                 "final_eval.trials": 0, "actor.hidden_dims": [16], "critic.hidden_dims": [16], **changes}
    return presets.resolve("cpu", overrides)


@pytest.mark.parametrize("seconds, saved_at_2", [(1e-9, True), (1e9, False)])
def test_latest_is_saved_on_a_time_interval_between_evaluations(tmp_path, seconds, saved_at_2):
    from croprl.learn.runner import CropRowRunner

    runner = CropRowRunner(_tiny_config(**{"eval.interval": 10, "checkpoint_seconds": seconds}), tmp_path)
    saves = []
    save = runner._save_as
    runner._save_as = lambda name: (saves.append((name, runner.iterations_done)), save(name))[1]
    runner.learn_until(3)
    assert (("latest", 2) in saves) == saved_at_2


def test_a_full_disk_is_a_clear_error_and_the_last_checkpoint_survives(tmp_path, monkeypatch):
    import errno

    path = save_checkpoint({"iteration": 1}, tmp_path / "latest.pt")

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full)
    with pytest.raises(CheckpointError, match="No space left on device.*previous checkpoint there is kept"):
        save_checkpoint({"iteration": 2}, path)
    monkeypatch.undo()
    assert load_checkpoint(path)["iteration"] == 1 and [p.name for p in tmp_path.iterdir()] == ["latest.pt"]


def test_resume_falls_back_to_best_keeps_the_best_score_and_clears_stale_temporaries(tmp_path, capsys):
    from croprl.learn.runner import CropRowRunner

    assert main(["train", "--iterations", "2", "--runs-dir", str(tmp_path), "--name", "r", *TINY]) == 0
    (run_dir,) = tmp_path.iterdir()
    checkpoints = run_dir / "checkpoints"
    best = load_checkpoint(checkpoints / "best.pt")
    (checkpoints / "latest.pt").unlink()
    (checkpoints / ".latest.pt.abc.tmp").write_bytes(b"half a write")
    assert main(["train", "--resume", str(run_dir), "--iterations", "3"]) == 0
    out = capsys.readouterr().out
    assert "latest.pt is missing; resuming from" in out and "resumed at iteration 2" in out
    assert not list(checkpoints.glob(".*.tmp"))
    # a latest.pt with a stale best score: the better one in best.pt wins on resume
    stale = load_checkpoint(checkpoints / "latest.pt")
    save_checkpoint({**stale, "best_score": -1.0}, checkpoints / "latest.pt")
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    runner = CropRowRunner(cfg, None)
    runner.load(checkpoints / "latest.pt")
    assert runner.best_score >= float(best["best_score"]) > -1.0


def _train_tiny(tmp_path, *extra):
    assert main(["train", "--iterations", "2", "--runs-dir", str(tmp_path), "--name", "r", *TINY, *extra]) == 0
    return next(tmp_path.iterdir())


def _edit_config(run_dir, edit):
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    edit(cfg)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))


@pytest.mark.parametrize(
    "edit, named",
    [
        (lambda c: c["actor"].update(hidden_dims=[64]), "actor.hidden_dims [32] -> [64]"),
        (lambda c: c["env"].update(history=2), "the actor's input size 2700 -> 1800"),
        (lambda c: c["critic"].update(observation="policy"), "critic.observation"),
    ],
)
def test_resume_refuses_an_edit_that_changes_the_networks_shapes(tmp_path, capsys, edit, named):
    run_dir = _train_tiny(tmp_path / "runs")
    _edit_config(run_dir, edit)
    capsys.readouterr()
    for extra in ([], ["--allow-config-change"]):  # no flag makes weights of another shape fit
        assert main(["train", "--resume", str(run_dir), "--iterations", "3", *extra]) == 2
        err = capsys.readouterr().err
        assert "changes the networks' shapes" in err and named in err and len(err.strip().splitlines()) == 1, err
    assert load_checkpoint(run_dir / "checkpoints" / "latest.pt")["iteration"] == 2


def test_resume_refuses_a_changed_world_or_seed_unless_allowed_and_then_records_it(tmp_path, capsys):
    run_dir = _train_tiny(tmp_path / "runs")

    def edit(cfg):
        cfg["world"]["lidar"]["mount_height"] = 0.60
        cfg["seed"] = 7

    _edit_config(run_dir, edit)
    capsys.readouterr()
    assert main(["train", "--resume", str(run_dir), "--iterations", "3"]) == 2
    err = capsys.readouterr().err
    assert "seed 0 -> 7" in err and "world.lidar.mount_height 0.4 -> 0.6" in err and "--allow-config-change" in err
    assert not (run_dir / "config_changes.yaml").exists()
    assert main(["train", "--resume", str(run_dir), "--iterations", "3", "--allow-config-change"]) == 0
    (entry,) = yaml.safe_load((run_dir / "config_changes.yaml").read_text())
    assert entry["iteration"] == 2 and entry["resumed_from"] == "latest.pt"
    assert entry["changes"] == {"seed": {"from": 0, "to": 7}, "world.lidar.mount_height": {"from": 0.4, "to": 0.6}}
    # the checkpoints written after it carry the config trained with: a plain resume now goes on
    assert load_checkpoint(run_dir / "checkpoints" / "latest.pt")["config"]["seed"] == 7
    assert main(["train", "--resume", str(run_dir), "--iterations", "4"]) == 0
    assert main(["train", "--iterations", "2", "--allow-config-change", *TINY, "--runs-dir", str(tmp_path)]) == 2


def test_resume_refuses_a_checkpoint_of_another_world(tmp_path, capsys):
    ours = _train_tiny(tmp_path / "ours")
    theirs = _train_tiny(tmp_path / "theirs", "--world", "clean")
    (ours / "checkpoints" / "latest.pt").write_bytes((theirs / "checkpoints" / "latest.pt").read_bytes())
    capsys.readouterr()
    assert main(["train", "--resume", str(ours), "--iterations", "3"]) == 2
    err = capsys.readouterr().err
    assert "world.name 'clean' -> 'default'" in err and "and " in err and "more" in err, err


def test_a_resume_after_a_kill_logs_each_iteration_once(tmp_path):
    """A run killed after its last checkpoint had logged iterations past it: the resumed run's values
    replace them in TensorBoard (purge_step), they are not shown twice."""
    run_dir = _train_tiny(tmp_path)
    checkpoints = run_dir / "checkpoints"
    at_2 = (checkpoints / "latest.pt").read_bytes()
    assert main(["train", "--resume", str(run_dir), "--iterations", "4"]) == 0
    (checkpoints / "latest.pt").write_bytes(at_2)  # as if killed after logging iterations 3 and 4
    assert main(["train", "--resume", str(run_dir), "--iterations", "4"]) == 0
    scalars = read_scalars(run_dir)
    for tag in ("Loss/surrogate", "Train/mean_reward", "Perf/total_env_steps"):
        assert scalars[tag][0] == [0, 1, 2, 3], tag


def test_torch_threads_auto_gives_the_update_the_faster_count_as_the_load_changes():
    from croprl.sim.threads import UpdateThreads

    threads = UpdateThreads("auto", cores=2, probe_every=5)
    assert threads.candidates == (1, 2) and threads.rollout == 1
    chosen = []
    for k in range(30):
        count = threads.next()
        chosen.append(count)
        busy = k >= 15  # another process takes a core halfway: two threads then wait for each other
        threads.record(count, {1: 1.5, 2: 3.7 if busy else 0.9}[count])
    assert chosen[:2] == [1, 2] and set(chosen[2:15]) - {2} == {1}  # idle: 2, the probes at 1
    assert chosen[-5:].count(1) >= 4  # loaded: 1 within a few updates, the probes at 2
    # and back: the load goes, and the first probe at 2 that beats 1 switches at once
    for _ in range(12):
        count = threads.next()
        chosen.append(count)
        threads.record(count, {1: 1.5, 2: 0.9}[count])
    assert chosen[-12:].count(2) >= 6 and chosen[-6:].count(2) >= 5  # 2 again, but for a probe at 1
    assert UpdateThreads("auto", cores=64).candidates == (1, 8) and UpdateThreads("auto", cores=1).candidates == (1,)
    pinned = UpdateThreads(2, cores=8)
    assert pinned.candidates == (2,) and pinned.rollout == 2 and "set in the config" in pinned.describe()
    assert presets.resolve("cpu")["torch_threads"] == "auto"
    with pytest.raises(ValueError, match="torch_threads must be auto or a whole number >= 1"):
        presets.resolve("cpu", {"torch_threads": 0})


def test_training_is_bit_identical_at_one_and_two_threads_and_logs_the_count(tmp_path, capsys):
    """What lets `auto` re-choose the count mid-run: it changes how fast a run goes, not what it learns."""
    from croprl.sim.threads import BIT_IDENTICAL_BATCH, UpdateThreads

    # 64 envs x 24 steps: mini-batches of 1536 row-map histories, big enough for PyTorch to use both threads
    sized = ("--num-envs", "64", "--set", "num_steps_per_env=24", "--set", "actor.hidden_dims=[128]")
    runs = {count: _train_tiny(tmp_path / str(count), *sized, "--set", f"torch_threads={count}") for count in (1, 2)}
    assert "PyTorch threads 2 (set in the config)" in capsys.readouterr().out
    one, two = (load_checkpoint(runs[c] / "checkpoints" / "latest.pt") for c in (1, 2))
    for key in ("actor_state_dict", "critic_state_dict"):
        for name, weights in one[key].items():
            assert torch.equal(weights, two[key][name]), name
    assert read_scalars(runs[2])["Perf/torch_threads"][1] == [2, 2]
    with mock.patch("croprl.sim.threads.usable_cores", return_value=2):
        auto = _train_tiny(tmp_path / "auto")
    assert "PyTorch threads auto: the update at 1 or 2" in capsys.readouterr().out
    assert yaml.safe_load((auto / "config.yaml").read_text())["torch_threads"] == "auto"
    assert read_scalars(auto)["Perf/torch_threads"][1] == [1, 2]  # each count measured once first
    used = yaml.safe_load((auto / "torch_threads.yaml").read_text())
    assert used == {"setting": "auto", "rollout": 1, "updates_at": {1: 1, 2: 1}}
    # past the batch where counts stop being bit-identical, auto holds one count: a seed fixes the run
    with mock.patch("croprl.sim.threads.usable_cores", return_value=2):
        held, cpu = UpdateThreads.for_run(presets.resolve("paper")), UpdateThreads.for_run(presets.resolve("cpu"))
    assert held.batch == 4096 * 24 > BIT_IDENTICAL_BATCH and held.candidates == (1,)
    assert "held for a batch of 98304 samples" in held.describe()
    assert cpu.batch == 256 * 24 <= BIT_IDENTICAL_BATCH and cpu.candidates == (1, 2)
    assert UpdateThreads("auto", cores=16, batch=4096 * 24).candidates == (8,)


def test_a_croprl_checkpoint_loads_in_plain_rsl_rl(tmp_path):
    """rsl-rl's own OnPolicyRunner.load (its `iter` and `infos` keys) takes croprl's latest.pt as it is."""
    from rsl_rl.runners import OnPolicyRunner

    from croprl.learn.runner import CropRowRunner

    cfg = _tiny_config()
    trained = CropRowRunner(cfg, tmp_path)
    trained.learn_until(2)
    fresh = CropRowRunner(cfg, None)
    assert OnPolicyRunner.load(fresh, str(tmp_path / "checkpoints" / "latest.pt")) is None
    assert fresh.current_learning_iteration == 2
    for name, weights in trained.alg.get_policy().state_dict().items():
        assert torch.equal(weights, fresh.alg.get_policy().state_dict()[name]), name
