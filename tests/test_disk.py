"""A full or read-only disk: every command says in one line which path it cannot write and why (exit 2),
and what was saved there before is kept whole.

Disks fail two ways here: simulated at the write layer (`os` as croprl.deploy.atomic sees it: fsync
fails as on a full disk, creating a file fails as on a read-only one), and for real on a 64 KiB
tmpfs, filled to its last byte or remounted read-only (as root; skipped where mounting is not allowed).
"""

from __future__ import annotations

import csv
import errno
import os
import subprocess
import types
from pathlib import Path

import pytest
import yaml

from croprl.cli import main
from croprl.deploy import atomic
from croprl.deploy.atomic import WriteError
from disk_support import failing_os

CAUSES = {"full": errno.ENOSPC, "read-only": errno.EROFS}
PREVIOUS = b"a result saved before"


class Disk:
    """A directory whose writes fail once `fail()` is called: simulated, or a real tmpfs."""

    def __init__(self, root: Path, how: str, real: bool, monkeypatch):
        self.root, self.how, self.real, self.monkeypatch = root, how, real, monkeypatch
        self.cause = CAUSES[how]

    def fail(self) -> None:
        if not self.real:
            self.monkeypatch.setattr(atomic, "os", failing_os(self.cause, "fsync" if self.how == "full" else "open"))
        elif self.how == "full":
            with open(self.root / "filler", "wb", buffering=0) as filler, pytest.raises(OSError):
                while True:  # to the last byte: every later write gets ENOSPC
                    filler.write(b"\0" * 4096)
        elif subprocess.run(["mount", "-o", "remount,ro", self.root], capture_output=True).returncode:
            pytest.skip("remounting read-only is not allowed here")


@pytest.fixture
def disk(request, tmp_path, monkeypatch):
    how, kind = request.param.split(", ")
    root = tmp_path / "disk"
    root.mkdir()
    real = kind == "tmpfs"
    if real:
        mount = ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", root]
        if os.geteuid() != 0 or subprocess.run(mount, capture_output=True).returncode:
            pytest.skip("mounting a tmpfs needs root, in a container that allows it")
    try:
        yield Disk(root, how, real, monkeypatch)
    finally:
        if real:
            subprocess.run(["umount", root], capture_output=True)


DISKS = ["full, simulated", "read-only, simulated", "full, tmpfs", "read-only, tmpfs"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A small policy, its export and a three-scan recording of it: what the commands read."""
    from croprl.learn.export import export_policy
    from croprl.learn.random_policy import small_checkpoint
    from croprl.sim2robot.parity import record_sim

    root = tmp_path_factory.mktemp("inputs")
    checkpoint = small_checkpoint(root / "policy.pt", seed=3, field={"amplitude": 0.0, "frequency": 1.8})
    onnx_path, _ = export_policy(checkpoint, root / "export")
    record_sim(checkpoint, root / "bag", scans=3)
    return types.SimpleNamespace(checkpoint=str(checkpoint), onnx=str(onnx_path), bag=str(root / "bag"),
                                 absent=str(root / "absent"))


TRAIN = ["--iterations", "1", "--num-envs", "4", *(f"--set={s}" for s in (
    "num_steps_per_env=4", "eval.trials=1", "eval.length=1.0", "final_eval.trials=0", "actor.hidden_dims=[8]",
    "critic.hidden_dims=[8]"))]


def command(name: str, root: Path, inputs) -> tuple[list[str], Path | None, str | None]:
    """(argv, the file its first write replaces, what it prints once its long work is done)."""
    short = ["--trials", "1", "--length", "1"]
    return {
        "train": (["train", "--runs-dir", str(root / "runs"), *TRAIN], None, None),
        "export": (["export", inputs.checkpoint, "--out", str(root / "export")], root / "export" / "policy.onnx", None),
        "replay": (["replay", inputs.bag, "--policy", inputs.onnx, "--out", str(root / "replay")],
                   root / "replay.csv", None),
        "scan": (["scan", "--noise-free", "--out", str(root / "scan.npz"), "--png"], root / "scan.npz", None),
        "eval": (["eval", "--policy", inputs.checkpoint, "--fields", "straight", *short, "--actions", "deterministic",
                  "--out", str(root / "eval")], root / "eval" / "sweep.csv", "100 % done"),
        "play": (["play", inputs.checkpoint, "--length", "1", "--out", str(root / "play.gif")], root / "play.gif",
                 "rendered frame"),
        "report": (["report", "--policy", inputs.checkpoint, "--no-history-policy", inputs.absent, "--robust-policy",
                    inputs.absent, "--logs", inputs.absent, *short, "--out", str(root / "report")],
                   root / "report" / "sweeps" / "policy-default-batched" / "sweep.csv", "croprl report: sweep 1 of"),
    }[name]


@pytest.mark.parametrize("disk", DISKS, indirect=True)
@pytest.mark.parametrize("name", ["train", "export", "replay", "scan", "eval", "play", "report"])
def test_every_command_names_the_path_it_cannot_write_and_keeps_what_was_there(name, disk, inputs, capsys):
    argv, previous, finished_work = command(name, disk.root, inputs)
    if previous is not None:
        previous.parent.mkdir(parents=True, exist_ok=True)
        previous.write_bytes(PREVIOUS)
    disk.fail()
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert err.startswith(f"croprl {name}: error: cannot write {disk.root}/"), err
    assert err.count("\n") == 1 and os.strerror(disk.cause) in err, err
    if previous is not None:
        assert previous.read_bytes() == PREVIOUS
    assert not list(disk.root.rglob(".*.tmp*"))  # no half-written temporary left behind
    if finished_work is not None:  # a read-only output is found before the work, a full disk only at the write
        assert (finished_work in out) == (disk.how == "full")


@pytest.mark.parametrize(
    "where, cause",
    [("open", errno.EROFS), ("inside the block", errno.ENOSPC), ("fsync", errno.ENOSPC), ("replace", errno.EXDEV)],
)
def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path, monkeypatch, where, cause):
    target = tmp_path / "result.csv"
    target.write_bytes(PREVIOUS)
    if where != "inside the block":
        monkeypatch.setattr(atomic, "os", failing_os(cause, where))
    with pytest.raises(WriteError) as failed, atomic.atomic_write(target, "w") as handle:
        handle.write("a new result")
        if where == "inside the block":  # a writer of its own (NumPy, PIL, matplotlib) meeting a full disk
            raise OSError(cause, os.strerror(cause))
    assert str(failed.value) == f"cannot write {target}: {os.strerror(cause)}; the previous file there is kept"
    assert failed.value.errno == cause and failed.value.filename == str(target)
    assert target.read_bytes() == PREVIOUS and os.listdir(tmp_path) == ["result.csv"]


def test_a_write_lands_whole_with_the_permissions_of_any_other_file(tmp_path):
    target = tmp_path / "new" / "result.csv"
    atomic.write_text(target, "a result\n")
    umask = os.umask(0)
    os.umask(umask)
    assert target.read_text() == "a result\n" and os.listdir(target.parent) == ["result.csv"]
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0o600: the robot's node may be another user


@pytest.mark.parametrize("failure", ["the later sweep fails", "the disk fills during the later sweep"])
def test_eval_keeps_each_finished_sweep_when_a_later_one_fails(inputs, tmp_path, monkeypatch, capsys, failure):
    from croprl.evaluate import protocol as evaluation

    evaluate_fields, calls = evaluation.evaluate_fields, []

    def second_fails(*args, **kwargs):
        calls.append(args)
        if len(calls) == 2 and failure == "the later sweep fails":
            raise ValueError("the deterministic controller diverged")
        if len(calls) == 2:
            monkeypatch.setattr(atomic, "os", failing_os(errno.ENOSPC, "fsync"))
        return evaluate_fields(*args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate_fields", second_fails)
    out = tmp_path / "eval"
    argv = ["eval", "--policy", inputs.checkpoint, "--fields", "straight", "--trials", "1", "--length", "1",
            "--out", str(out)]
    assert main(argv) == 2
    assert capsys.readouterr().err.count("\n") == 1
    with open(out / "sweep.csv") as handle:
        assert [row["actions"] for row in csv.DictReader(handle)] == ["sampled"]
    saved = yaml.safe_load((out / "sweep.yaml").read_text())
    assert saved["actions"] == ["sampled"] and saved["complete"] is False
    assert "**sampled actions**" in (out / "sweep.md").read_text()


@pytest.mark.parametrize("out, message", [("play.mp4", "ending in .gif"), ("taken.gif", "is a directory")])
def test_play_refuses_an_out_it_cannot_write_before_the_episode(inputs, tmp_path, capsys, out, message):
    (tmp_path / "taken.gif").mkdir()
    assert main(["play", inputs.checkpoint, "--length", "1", "--out", str(tmp_path / out)]) == 2
    stdout, err = capsys.readouterr()
    assert message in err and err.count("\n") == 1 and "play:" not in stdout
