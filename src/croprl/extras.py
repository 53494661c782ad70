"""Which extra of croprl a missing module belongs to, so that a command can say what to install.

The base install is the robot's: `croprl.deploy` and `croprl replay`, on NumPy and onnxruntime. The
simulator's commands need the `sim` extra, the sim-to-sim check `mujoco` and the ROS 2 node `ros2`.
A command that meets a missing module of an extra exits with one line naming the extra; any other
ImportError (a module of croprl's own, a library installed but broken) keeps its traceback.
"""

from __future__ import annotations

EXTRAS = {  # top-level module -> the extra that installs it
    **dict.fromkeys(("torch", "numba", "rsl_rl", "tensordict", "yaml", "tensorboard", "gymnasium"), "sim"),
    **dict.fromkeys(("matplotlib", "PIL", "onnx", "onnxscript"), "sim"),  # figures, export
    "mujoco": "mujoco",
    **dict.fromkeys(("rclpy", "sensor_msgs", "geometry_msgs"), "ros2"),
}
WHAT = {"sim": "the simulator", "mujoco": "MuJoCo", "ros2": "ROS 2"}


def missing_extra(error: BaseException) -> str | None:
    """The extra whose module `error`, or the error it was raised from, failed to import; None if none's."""
    seen: BaseException | None = error
    while seen is not None:
        # a wrapper such as croprl.sim.physics.mujoco's "needs MuJoCo" names no module: the import that failed is its
        # cause. Only a module that is not there counts: one that is there but broken keeps its traceback.
        if isinstance(seen, ModuleNotFoundError) and seen.name:
            return EXTRAS.get(seen.name.partition(".")[0])
        seen = seen.__cause__ or seen.__context__
    return None


def install_hint(command: str, extra: str) -> str:
    return f'croprl {command}: needs {WHAT[extra]}; install it with: pip install "croprl[{extra}]"'
