"""The ROS 2 node: PointCloud2 in, geometry_msgs/msg/Twist out on /cmd_vel, through `RowFollower`.

    python -m croprl.deploy.node --ros-args -p policy:=/path/to/policy.onnx

Parameters: `policy` (the exported .onnx, its .json beside it), `cloud_topic` (/velodyne_points),
`cmd_topic` (/cmd_vel), `watchdog_rate` (Hz, how often staleness is checked and a stop re-sent),
`scan_timeout` (s), `min_points`, `min_occupied_cells`, `mount_height` (m, this robot's sensor height,
checked at start; < 0: only the per-scan ground check), `row_spacing` (m, the field's row spacing, a farm
setting: needed by a policy whose row map is in units of it; < 0: none given), `reliable` (subscribe
RELIABLE instead of the sensor-data best-effort QoS).

Scans are timed by their arrival on the node's clock, so the watchdog and the history gaps use one
clock whatever the driver stamps. Nothing a message contains can stop the node: a cloud that does
not decode or cannot be used publishes a stop and logs why (throttled), and so does silence.
SIGINT or SIGTERM ends it with a last stop published.
Needs the `ros2` extra (the community rclpy wheels); the rest of croprl.deploy does not.

Every parameter is checked before anything runs, and a bad one ends the node at once with one line,
`croprl node: <parameter>: <what is wrong>`, and exit code 2: a number out of its bounds (the
watchdog's limits are `WatchdogConfig`'s own; a `watchdog_rate` of 1e-6 Hz would never time the
silence), of the wrong type (`row_spacing:=abc`; an int stands for a float, `mount_height:=1` is 1 m),
empty (`policy:=`), or a parameter the node does not have (a misspelt one would leave its default
silently). The parameters are declared from the overrides as given and converted here, since rclpy
refuses a parameter declared as a double that arrives as an integer with an exception of its own.
"""

from __future__ import annotations

import re
import signal
import sys
from dataclasses import dataclass

import rclpy
import rclpy.executors
from geometry_msgs.msg import Twist
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_topic_name import validate_topic_name
from sensor_msgs.msg import PointCloud2

from croprl.deploy.config import MOUNT_HEIGHT, ROW_SPACING, Bounds, DeployConfigError, find_config
from croprl.deploy.follower import Command, RowFollower, WatchdogConfig
from croprl.deploy.pointcloud2 import CloudError, decode
from croprl.deploy.reasons import INTERNAL_ERROR, UNDECODABLE
from croprl.deploy.watchdog import BOUNDS as WATCHDOG_BOUNDS

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and what a launch system sends
SPIN_PERIOD = 0.05  # s, the longest a signal waits for the loop to notice it
# at least once a revolution, so that a stop comes within 0.1 s of scan_timeout; past 200 Hz the timer
# takes the core the scans need
WATCHDOG_RATE = Bounds(10.0, 200.0, "Hz")
NOT_GIVEN = -1.0  # mount_height, row_spacing: any negative value (a parameter cannot be None)
PARAMETERS = {  # name: default
    "policy": "",
    "cloud_topic": "/velodyne_points",
    "cmd_topic": "/cmd_vel",
    "watchdog_rate": 20.0,
    "scan_timeout": WatchdogConfig.scan_timeout,
    "min_points": WatchdogConfig.min_points,
    "min_occupied_cells": WatchdogConfig.min_occupied_cells,
    "mount_height": NOT_GIVEN,
    "row_spacing": NOT_GIVEN,
    "reliable": False,
}
RCLPY_OWN = ("use_sim_time", "start_type_description_service")  # what every rclpy node declares itself


@dataclass(frozen=True)
class Settings:
    """The node's parameters, checked."""

    policy: str
    cloud_topic: str
    cmd_topic: str
    watchdog_rate: float  # Hz
    watchdog: WatchdogConfig
    mount_height: float | None  # m, None: not given
    row_spacing: float | None  # m, None: not given
    reliable: bool


def settings(given: dict) -> Settings:
    """The settings `given` parameters (name: value, as rclpy parsed them) make, every one checked;
    DeployConfigError `<parameter>: <what is wrong>` for the first that cannot be used."""
    unknown = sorted(set(given) - set(PARAMETERS) - set(RCLPY_OWN))
    if unknown:
        raise DeployConfigError(f"{unknown[0]}: the node has no such parameter (it has {', '.join(PARAMETERS)})")
    value = {**PARAMETERS, **{name: v for name, v in given.items() if name in PARAMETERS}}
    if value["policy"] == "":
        raise DeployConfigError("policy: is empty: pass --ros-args -p policy:=/path/to/policy.onnx")
    for name in ("policy", "cloud_topic", "cmd_topic"):
        if not isinstance(value[name], str):
            raise DeployConfigError(f"{name}: must be a string, got {value[name]!r}")
    for name in ("cloud_topic", "cmd_topic"):
        try:
            validate_topic_name(value[name])
        except InvalidTopicNameException as error:
            why = str(error).splitlines()[0].rstrip(":")  # the rest draws a caret under the character: not a line
            raise DeployConfigError(f"{name}: {value[name]!r} is not a topic name ({why})") from None
    limits = {name: bounds.check(name, value[name]) for name, bounds in WATCHDOG_BOUNDS.items()}
    if not isinstance(value["reliable"], bool):
        raise DeployConfigError(f"reliable: must be true or false, got {value['reliable']!r}")
    return Settings(
        policy=value["policy"],
        cloud_topic=value["cloud_topic"],
        cmd_topic=value["cmd_topic"],
        watchdog_rate=WATCHDOG_RATE.check("watchdog_rate", value["watchdog_rate"]),
        watchdog=WatchdogConfig(**limits),
        mount_height=_unless_negative("mount_height", value["mount_height"], MOUNT_HEIGHT),
        row_spacing=_unless_negative("row_spacing", value["row_spacing"], ROW_SPACING),
        reliable=value["reliable"],
    )


def _unless_negative(name: str, value, bounds: Bounds) -> float | None:
    if isinstance(value, int | float) and not isinstance(value, bool) and value < 0:
        return None
    try:
        return bounds.check(name, value)
    except DeployConfigError as error:
        raise DeployConfigError(f"{error} (or < 0: not given)") from None


def follower_for(s: Settings) -> RowFollower:
    """The follower the settings describe; DeployConfigError naming the parameter a refusal concerns."""
    try:
        config, _ = find_config(s.policy)
    except DeployConfigError as error:
        raise DeployConfigError(f"policy: {error}") from None
    try:
        follower = RowFollower(s.policy, s.watchdog, row_spacing=s.row_spacing)
    except DeployConfigError as error:
        needs = config.row_map.per_row_spacing and s.row_spacing is None
        raise DeployConfigError(f"{'row_spacing' if needs else 'policy'}: {error}") from None
    if s.mount_height is None:
        return follower
    try:  # built again with the mount, so that a refusal here is the mount height's, not the policy's
        return RowFollower(s.policy, s.watchdog, mount_height=s.mount_height, row_spacing=s.row_spacing)
    except DeployConfigError as error:
        raise DeployConfigError(f"mount_height: {error}") from None


class RowFollowerNode(Node):
    def __init__(self, **kwargs):
        # declared as given and converted by `settings`: rclpy would raise its own exception for
        # `mount_height:=1`, an integer where a double is declared
        super().__init__("croprl_row_follower", automatically_declare_parameters_from_overrides=True, **kwargs)
        given = {name: self.get_parameter(name).value for name in self.list_parameters([], 0).names}
        s = settings(given)  # every parameter checked before anything is built
        self.follower = follower_for(s)
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE) if s.reliable else qos_profile_sensor_data
        self.publisher = self.create_publisher(Twist, s.cmd_topic, 10)
        self.subscription = self.create_subscription(PointCloud2, s.cloud_topic, self.on_cloud, qos)
        self.timer = self.create_timer(1.0 / s.watchdog_rate, self.on_watchdog)
        self._logged: str | None = None  # the stop reason last logged
        cfg = self.follower.config
        self.get_logger().info(
            f"driving at {cfg.speed} m/s from {s.cloud_topic} to {s.cmd_topic} with {self.follower.model_path} "
            f"(rings {list(cfg.sensor.rings)}, history {cfg.history})"
        )

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_cloud(self, msg: PointCloud2) -> None:
        try:
            cloud = decode(msg)
        except CloudError as error:
            self.publish(self.follower.stop(f"undecodable PointCloud2: {error}", code=UNDECODABLE))
            return
        except Exception as error:  # a message no check foresaw must stop the robot, not the node
            self.publish(self.follower.stop(f"decoding raised {type(error).__name__}: {error}", code=INTERNAL_ERROR))
            return
        self.publish(self.follower.step(cloud, stamp=self.now()))  # step stops, never raises, on any scan

    def on_watchdog(self) -> None:
        command = self.follower.check(self.now())
        if command is not None:
            self.publish(command)

    def publish(self, command: Command) -> None:
        reason = self.follower.stop_reason
        if reason is not None and reason != self._logged:
            self.get_logger().warning(f"stop: {reason}")  # each new reason once; a repeat is the same news
        self._logged = reason
        twist = Twist()
        twist.linear.x = float(command.v)
        twist.angular.z = float(command.omega)
        self.publisher.publish(twist)


def main(argv: list[str] | None = None) -> int:
    # rclpy's own SIGINT handler shuts the context down and then raises KeyboardInterrupt wherever the
    # interpreter happens to be: inside a callback's publish, or in the clean-up below, which then
    # dies with a traceback (exit 1). Here a signal only asks the loop to end; the clean-up runs whole.
    args = sys.argv if argv is None else argv
    try:
        _check_rules(args)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except DeployConfigError as error:
        return _refused(str(error))
    except RuntimeError as error:  # rcl's RCLError: arguments it cannot parse (a YAML value cut short)
        rclpy.try_shutdown()
        return _refused(_unparsed(error))
    asked: list[int] = []
    previous = {sig: signal.signal(sig, lambda number, _frame: asked.append(number)) for sig in STOP_SIGNALS}
    node = None
    try:
        try:
            node = RowFollowerNode()
        except DeployConfigError as error:
            return _refused(str(error))
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while rclpy.ok() and not asked:
                executor.spin_once(timeout_sec=SPIN_PERIOD)
        except rclpy.executors.ExternalShutdownException:
            pass
        finally:
            _leave_stopped(node)
            executor.shutdown()
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def _check_rules(args: list[str]) -> None:
    """A `-p` rule without `name:=value`: rcl refuses it in words that name no parameter (after a log line
    of its own), and `policy:=` with an empty path is the likeliest way to write one."""
    ros_args = False
    for arg, rule in zip(args, [*args[1:], ""], strict=True):
        ros_args = (ros_args or arg == "--ros-args") and arg != "--"
        if not (ros_args and arg in ("-p", "--param")):
            continue
        name, assigns, value = rule.partition(":=")
        name = name.rpartition(":")[2]  # a rule may name its node first: node:name:=value
        example = f"{arg} {name or 'NAME'}:={'/path/to/policy.onnx' if name == 'policy' else 'VALUE'}"
        if not (assigns and value):
            raise DeployConfigError(f"{name or arg}: '{arg} {rule}' gives no value (write {example})")


def _unparsed(error: RuntimeError) -> str:
    """rcl's refusal of the arguments, as `<parameter>: <what>` where it names the rule it could not parse."""
    message = str(error).partition(", at ")[0]  # the rest is rcl's source locations
    rule = re.search(r"rule: '(?:-p|--param) ([^']*)'\. Error: (.*)", message)
    if rule is None:
        return f"--ros-args: {message}"
    return f"{rule[1].partition(':=')[0].rpartition(':')[2]}: rcl cannot parse '{rule[1]}' ({rule[2]})"


def _refused(line: str) -> int:
    print(f"croprl node: {line}", file=sys.stderr)
    return 2


def _leave_stopped(node: RowFollowerNode) -> None:
    """A last zero velocity, where the context still lets one out (a shutdown from outside may not)."""
    if rclpy.ok():
        try:
            node.publish(Command(0.0, 0.0))
        except Exception as error:  # the context went down between the check and the publish
            print(
                f"croprl node: the final stop could not be published ({type(error).__name__}: {error})", file=sys.stderr
            )


if __name__ == "__main__":
    sys.exit(main())
