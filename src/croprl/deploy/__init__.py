"""Deployment: drive a robot from real point clouds with an exported policy, without PyTorch.

    croprl export runs/<run>                       # policy.onnx + policy.json beside it
    follower = RowFollower("runs/<run>/policy.json")
    v, omega = follower.step(points, ring)         # one LiDAR scan -> the command (or a stop, and why)

Modules: `config` (the JSON the runtime preprocesses by), `channels` (the policy's channels, by ring in
its sensor's numbering checked by elevation, the sensor's identity), `beams` (a unit-calibrated sensor's
channels from its scan's beams), `coverage` (does a scan cover the policy's sector), `corridor` (plants on
both sides of the robot), `ground` (the mount height from the scan's own ground), `watchdog` (its
limits, stamps and clocks), `reasons` (the stop codes), `follower` (the runtime), `pointcloud2`
(PointCloud2 decoding by its field table), `recordings` (rosbag2 and .pcd readers) and `mcap_crc`
(MCAP's checksums), `replay` (`croprl replay`), `node` (the ROS 2 node), `bench` (the timing, on a
recording).

This package is the robot install (`pip install "croprl[robot]"`): it imports nothing of the
simulator, training or evaluation (tests/test_robot_install.py holds it to that). The tools that hold
it against the simulator live on the simulator's side, in `croprl.sim2robot`.
"""

from croprl.deploy.config import DeployConfig, DeployConfigError
from croprl.deploy.follower import STOP, Command, RowFollower, WatchdogConfig
from croprl.deploy.reasons import ScanError

__all__ = ["STOP", "Command", "DeployConfig", "DeployConfigError", "RowFollower", "ScanError", "WatchdogConfig"]
