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
"""

from __future__ import annotations

import math
import signal
import sys

import rclpy
import rclpy.executors
from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import PointCloud2

from croprl.deploy.config import DeployConfigError
from croprl.deploy.follower import Command, RowFollower, WatchdogConfig
from croprl.deploy.pointcloud2 import CloudError, decode
from croprl.deploy.reasons import INTERNAL_ERROR, UNDECODABLE

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and what a launch system sends
SPIN_PERIOD = 0.05  # s, the longest a signal waits for the loop to notice it


class RowFollowerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("croprl_row_follower", **kwargs)
        policy = self.declare_parameter("policy", "").value
        cloud_topic = self.declare_parameter("cloud_topic", "/velodyne_points").value
        cmd_topic = self.declare_parameter("cmd_topic", "/cmd_vel").value
        rate = float(self.declare_parameter("watchdog_rate", 20.0).value)
        timeout = float(self.declare_parameter("scan_timeout", WatchdogConfig.scan_timeout).value)
        min_points = int(self.declare_parameter("min_points", WatchdogConfig.min_points).value)
        min_cells = int(self.declare_parameter("min_occupied_cells", WatchdogConfig.min_occupied_cells).value)
        mount_height = float(self.declare_parameter("mount_height", -1.0).value)
        row_spacing = float(self.declare_parameter("row_spacing", -1.0).value)
        reliable = bool(self.declare_parameter("reliable", False).value)
        if not policy:
            raise DeployConfigError("parameter 'policy' is empty: pass --ros-args -p policy:=/path/to/policy.onnx")
        if not (math.isfinite(rate) and rate > 0):
            raise DeployConfigError(f"parameter 'watchdog_rate' must be a finite number > 0 Hz, got {rate}")
        if not math.isfinite(mount_height):
            raise DeployConfigError(
                f"parameter 'mount_height' must be a finite number (< 0: unchecked), got {mount_height}"
            )
        if not math.isfinite(row_spacing):
            raise DeployConfigError(f"parameter 'row_spacing' must be a finite number (< 0: none), got {row_spacing}")
        self.follower = RowFollower(
            policy,
            WatchdogConfig(scan_timeout=timeout, min_points=min_points, min_occupied_cells=min_cells),
            mount_height=mount_height if mount_height >= 0 else None,
            row_spacing=row_spacing if row_spacing >= 0 else None,
        )
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE) if reliable else qos_profile_sensor_data
        self.publisher = self.create_publisher(Twist, cmd_topic, 10)
        self.subscription = self.create_subscription(PointCloud2, cloud_topic, self.on_cloud, qos)
        self.timer = self.create_timer(1.0 / rate, self.on_watchdog)
        self._logged: str | None = None  # the stop reason last logged
        cfg = self.follower.config
        self.get_logger().info(
            f"driving at {cfg.speed} m/s from {cloud_topic} to {cmd_topic} with {self.follower.model_path} "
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
    rclpy.init(args=argv if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    asked: list[int] = []
    previous = {sig: signal.signal(sig, lambda number, _frame: asked.append(number)) for sig in STOP_SIGNALS}
    node = None
    try:
        try:
            node = RowFollowerNode()
        except (DeployConfigError, ValueError) as error:
            print(f"croprl node: error: {error}", file=sys.stderr)
            return 2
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
