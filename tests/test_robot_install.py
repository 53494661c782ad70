"""The robot install: croprl.deploy and `croprl replay` without the simulator, PyTorch or Numba.

Subprocesses run with a `sitecustomize` that makes unimportable what `pip install "croprl[robot]"`
leaves out, the simulator's libraries, and for the robot package's own tests croprl's simulator,
training and evaluation modules too. There every module of croprl.deploy imports, a RowFollower
drives from a recorded scan, `croprl replay` writes the simulator's commands, and `croprl train` and
the other simulator commands say in one line which extra to install. A static walk over
croprl.deploy's imports says the same without running anything. (CI also builds a real `.[robot]`
venv and replays a recording with it: .ci/run.)"""

from __future__ import annotations

import ast
import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import croprl
from croprl.learn.export import export_policy
from croprl.learn.random_policy import small_checkpoint
from croprl.sim2robot.parity import record_sim

SRC = Path(croprl.__file__).parent
# what a robot install lacks: the `sim` extra's libraries (and what they bring), and the test tools;
# not PyYAML, which the ros2 extra's rclpy needs too
SIMULATOR_LIBRARIES = {
    "torch", "numba", "llvmlite", "rsl_rl", "tensordict", "matplotlib", "PIL", "tensorboard", "gymnasium",
    "onnx", "onnxscript", "mujoco", "trimesh", "embreex",
}  # fmt: skip
# croprl's modules a robot install may load (and croprl.deploy.*); every other one is the simulator's side
ROBOT_MODULES = {
    "croprl", "croprl.deploy", "croprl.rowmap", "croprl.policy_io", "croprl.cli", "croprl.extras", "croprl.config_spec",
    "croprl.ranges", "croprl.yaml_io", "croprl.world", "croprl.learn", "croprl.learn.presets",
}  # fmt: skip
ROBOT_LIBRARIES = {"numpy", "onnxruntime", "rosbags", "pypcd4", "rclpy", "sensor_msgs", "geometry_msgs"}

SITECUSTOMIZE = """
import sys

LIBRARIES = {libraries!r}
ROBOT = {robot!r}  # None: every croprl module imports, as in a real robot install (croprl's wheel holds them all)


class RobotInstall:
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        simulator_side = ROBOT is not None and top == "croprl" and name not in ROBOT
        if top in LIBRARIES or (simulator_side and not name.startswith(("croprl.deploy.", "croprl.world."))):
            raise ModuleNotFoundError(f"No module named {{name!r}} (not in a robot install)", name=name)
        return None


sys.meta_path.insert(0, RobotInstall())
"""


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """A recorded bag and an exported policy, made on the simulator's side, and a runner of blocked Pythons:
    run(...) lacks the simulator's libraries and croprl's simulator modules, run(..., install=True) only the
    libraries, as an installed `croprl[robot]` does."""
    root = tmp_path_factory.mktemp("robot")
    checkpoint = small_checkpoint(root / "policy.pt", seed=3, field={"amplitude": 0.0, "frequency": 1.8})
    onnx_path, _ = export_policy(checkpoint, root / "export")
    record = record_sim(checkpoint, root / "bag", scans=8)
    for site, robot in (("package", sorted(ROBOT_MODULES)), ("install", None)):
        (root / site).mkdir()
        text = SITECUSTOMIZE.format(libraries=sorted(SIMULATOR_LIBRARIES), robot=robot)
        (root / site / "sitecustomize.py").write_text(text)

    def run(*args: str, install: bool = False) -> subprocess.CompletedProcess:
        path = os.pathsep.join([str(root / ("install" if install else "package")), str(SRC.parent)])
        env = {**os.environ, "PYTHONPATH": path}
        return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=120)

    return record, onnx_path, run


def test_the_blocked_interpreter_lacks_the_simulator(robot):
    *_, run = robot
    for module in ("torch", "numba", "croprl.sim.env", "croprl.sim2robot.parity"):
        out = run("-c", f"import {module}")
        assert out.returncode == 1 and "not in a robot install" in out.stderr, (module, out.stderr)


def test_every_deploy_module_imports_and_a_row_follower_drives(robot):
    record, onnx_path, run = robot
    code = f"""
import importlib, importlib.util, pkgutil
import croprl.deploy
from croprl.deploy import RowFollower
from croprl.deploy.recordings import read_scans

names = [m.name for m in pkgutil.iter_modules(croprl.deploy.__path__, "croprl.deploy.")]
for name in names:
    if name == "croprl.deploy.node" and importlib.util.find_spec("rclpy") is None:
        continue  # the node needs the ros2 extra
    importlib.import_module(name)
print(sorted(names))
follower = RowFollower({str(onnx_path)!r})
print(follower.step(next(read_scans({str(record.bag)!r})).cloud))
"""
    out = run("-c", code)
    assert out.returncode == 0, out.stderr
    modules, command = out.stdout.splitlines()
    assert "'croprl.deploy.follower'" in modules and "'croprl.deploy.replay'" in modules
    assert command.startswith("Command(v=0.563")


def test_croprl_replay_runs_without_the_simulator(robot, tmp_path):
    record, onnx_path, run = robot
    assert run("-m", "croprl.cli", "replay", "--help").returncode == 0
    out = run("-m", "croprl.cli", "replay", str(record.bag), "--policy", str(onnx_path), "--out", str(tmp_path / "r"))
    assert out.returncode == 0, out.stderr
    with open(tmp_path / "r.csv") as handle:
        omega = [float(row["omega_radps"]) for row in csv.DictReader(handle)]
    np.testing.assert_allclose(omega, record.omega, atol=1e-5)  # what the policy commanded in the simulator
    assert "the GIF needs matplotlib" in out.stderr and not (tmp_path / "r.gif").exists()


@pytest.mark.parametrize(
    "command",
    ["train", "eval --controller geometric", "report", "play run.pt", "export run", "scan", "bench"],
)
def test_simulator_commands_name_the_extra_in_one_line(robot, command):
    *_, run = robot
    out = run("-m", "croprl.cli", *command.split(), install=True)
    name = command.split()[0]
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == f'croprl {name}: needs the simulator; install it with: pip install "croprl[sim]"\n'


@pytest.mark.parametrize("install", [False, True], ids=["package", "install"])
def test_croprl_world_prints_and_checks_a_world_without_the_simulator(robot, tmp_path, install):
    *_, run = robot
    out = run("-m", "croprl.cli", "world", "default", install=install)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("name: default\nfield:\n") and "lidar:" in out.stdout
    mine = tmp_path / "my.yaml"
    mine.write_text(out.stdout.replace("name: default", "name: mine", 1))
    out = run("-m", "croprl.cli", "world", str(mine), install=install)
    assert out.returncode == 0 and out.stdout.startswith("name: mine\n"), out.stderr
    mine.write_text(mine.read_text().replace("row_spacing: 0.7", "row_spacing: -1.0", 1))
    out = run("-m", "croprl.cli", "world", str(mine), install=install)
    assert out.returncode == 2 and out.stdout == "" and len(out.stderr.splitlines()) == 1
    assert "row_spacing" in out.stderr


def test_the_robot_install_declares_what_croprl_world_reads_and_writes_yaml_with():
    import tomllib

    project = tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())["project"]
    assert any(dep.lower().startswith("pyyaml") for dep in project["dependencies"])


# -- statically: what the robot's modules import, anywhere in them ---------------------------------


def _imports(tree: ast.AST, package: str) -> set[str]:
    """Every module `tree` (a module of `package`) imports, at module level or in a function, by dotted name."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(part for part in (base, node.module) if part)
            found.add(module)
            if module == "croprl":  # `from croprl import rowmap` imports the module croprl.rowmap
                found.update(f"croprl.{a.name}" for a in node.names if not a.name.startswith("__"))
    return found - {"__future__"}


def _allowed(module: str) -> bool:
    top = module.partition(".")[0]
    if top == "croprl":
        return module in ROBOT_MODULES or module.startswith(("croprl.deploy.", "croprl.world."))
    return top in sys.stdlib_module_names or top in ROBOT_LIBRARIES


def test_croprl_deploy_imports_nothing_of_the_simulator():
    files = sorted((SRC / "deploy").glob("*.py"))
    assert len(files) >= 9
    found = {
        f"{path.name}: {module}"
        for path in files
        for module in _imports(ast.parse(path.read_text()), "croprl.deploy")
        if not _allowed(module)
    }
    # replay's GIF, where matplotlib is installed (it is not on the robot: replay then writes the CSV only)
    assert found <= {"replay.py: matplotlib", "replay.py: matplotlib.pyplot", "replay.py: matplotlib.animation"}


def test_the_world_tree_and_the_bottom_layer_import_nothing_of_the_simulator():
    # a world is data: the robot reads it (`croprl world`, policy.json) without torch or numba. PyYAML
    # reads world files (a plain YAML parser); rowmap and policy_io import torch only when handed a tensor
    def module_level(tree):
        return ast.Module(body=[n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)], type_ignores=[])

    world = sorted((SRC / "world").glob("*.py"))
    bottom = [SRC / n for n in ("rowmap.py", "policy_io.py", "config_spec.py", "yaml_io.py", "ranges.py")]
    trees = {path: ast.parse(path.read_text()) for path in world + bottom}
    trees.update({path: module_level(trees[path]) for path in bottom})
    found = {
        f"{path.name}: {module}"
        for path, tree in trees.items()
        for module in _imports(tree, "croprl")
        if not _allowed(module) and module != "yaml"
    }
    assert found == set()


def test_the_package_and_its_command_line_import_only_the_robot_at_module_level():
    # cli.py imports each simulator command's module when that command runs, never before
    for name in ("__init__.py", "cli.py", "extras.py", "learn/__init__.py", "learn/presets.py"):
        tree = ast.parse((SRC / name).read_text())
        module_level = ast.Module(body=[n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)])
        imports = _imports(module_level, "croprl")
        assert all(_allowed(module) for module in imports), (name, sorted(imports))


def test_a_missing_module_is_traced_to_its_extra_and_other_import_errors_are_not():
    from croprl.extras import install_hint, missing_extra

    def raised(make):
        try:
            make()
        except ImportError as error:
            return error

    def wrapped():  # as croprl.sim.physics.mujoco words a missing MuJoCo: the name is on the cause
        try:
            raise ModuleNotFoundError("No module named 'mujoco'", name="mujoco")
        except ImportError as error:
            raise ImportError("croprl.sim.physics.mujoco needs MuJoCo") from error

    assert missing_extra(ModuleNotFoundError(name="torch.nn")) == "sim"
    assert missing_extra(raised(wrapped)) == "mujoco"
    assert missing_extra(ModuleNotFoundError(name="rclpy")) == "ros2"
    assert missing_extra(ModuleNotFoundError(name="croprl.typo")) is None  # a bug keeps its traceback
    assert missing_extra(ImportError("cannot import name 'x' from 'torch'", name="torch")) is None  # torch is there
    assert install_hint("eval", "mujoco") == 'croprl eval: needs MuJoCo; install it with: pip install "croprl[mujoco]"'
