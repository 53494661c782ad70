"""The ROS 2 node, for real: DDS over loopback inside a network namespace of its own.

The test records simulator scans as a rosbag2, starts `python -m croprl.deploy.node` and a test
publisher inside `unshare -rn` (a user and network namespace with only loopback: nothing leaves
the machine, no other ROS graph is seen), publishes the recorded messages byte for byte, one at a
time, and collects the Twist on /cmd_vel each one produces. Those must equal what `RowFollower`
computes from the same scans, and what the policy commanded inside the simulator; bad clouds in
the middle must give stops without killing the node, and silence a watchdog stop.

Run as a script (`python test_deploy_ros2.py BAG POLICY OUT`) this file is the part inside the namespace.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

GOOD_BEFORE, GOOD_AFTER = 6, 6  # good scans before and after the bad ones
SCAN_TIMEOUT = 3.0  # s, long enough that a slow CI machine never trips it between lockstep scans


def _namespace_available() -> bool:
    try:
        return subprocess.run(["unshare", "-rn", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    pytest.importorskip("rclpy", reason="the ros2 extra (community rclpy wheels) is not installed")
    if not _namespace_available():
        pytest.skip("unshare -rn (user + network namespace) is not permitted here")
    from croprl.learn.export import export_policy
    from croprl.learn.random_policy import small_checkpoint
    from croprl.sim2robot.parity import record_sim

    root = tmp_path_factory.mktemp("ros2")
    checkpoint = small_checkpoint(root / "policy.pt", seed=3, field={"amplitude": 0.0, "frequency": 1.8})
    onnx_path, _ = export_policy(checkpoint, root / "export")
    record = record_sim(checkpoint, root / "bag", scans=GOOD_BEFORE + GOOD_AFTER)
    assert len(record.omega) == GOOD_BEFORE + GOOD_AFTER, "the random policy collided too soon for this test"
    return record, onnx_path, root


def test_node_publishes_what_rowfollower_computes(recording):
    from croprl.deploy.follower import RowFollower, WatchdogConfig
    from croprl.deploy.pointcloud2 import CloudError
    from croprl.deploy.recordings import read_scans

    record, onnx_path, root = recording
    out = root / "node-result.json"
    env = {**os.environ, "ROS_LOG_DIR": str(root / "ros-log"), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    inner = subprocess.run(
        ["unshare", "-rn", sys.executable, __file__, str(record.bag), str(onnx_path), str(out)],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
    )
    assert inner.returncode == 0, f"inside the namespace:\n{inner.stdout[-3000:]}\n{inner.stderr[-3000:]}"
    result = json.loads(out.read_text())

    # what RowFollower says for the same sequence: good scans, an empty cloud, a truncated one, good scans
    follower = RowFollower(onnx_path, WatchdogConfig(scan_timeout=SCAN_TIMEOUT))
    scans = [s.cloud for s in read_scans(record.bag)]
    expected = [follower.step(c) for c in scans[:GOOD_BEFORE]]
    expected.append(follower.step(scans[0][:0]))
    expected.append(follower.stop(str(CloudError("truncated"))))
    expected += [follower.step(c) for c in scans[GOOD_BEFORE:]]

    got = result["replies"]
    assert len(got) == len(expected)
    for (v, omega), want in zip(got, expected, strict=True):
        assert v == pytest.approx(want.v, abs=1e-9)
        assert omega == pytest.approx(want.omega, abs=1e-9)
    bad = got[GOOD_BEFORE : GOOD_BEFORE + 2]
    assert bad == [[0.0, 0.0], [0.0, 0.0]], "a bad cloud must stop the robot"
    # parity with the simulator where the history was unbroken (before the bad clouds reset it)
    sim = np.array(record.omega[:GOOD_BEFORE])
    assert np.abs(np.array([w for _, w in got[:GOOD_BEFORE]]) - sim).max() < 1e-5
    assert result["watchdog_stop_after_s"] >= SCAN_TIMEOUT * 0.9, "silence must be met by a stop, not at once"
    assert result["node_alive"], "the node must survive bad clouds"
    assert result["node_exit"] == 0, f"the node exited {result['node_exit']} on SIGINT:\n{result['node_log']}"
    log = result["node_log"]
    assert "stop: undecodable_cloud: undecodable PointCloud2" in log and "stop: no_points: " in log, log


# ------------------------------------------------------------------------------------------------
# The node's parameters, in this process (no namespace: the node refuses before it subscribes to anything)
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    pytest.importorskip("rclpy", reason="the ros2 extra (community rclpy wheels) is not installed")
    from croprl.learn.export import export_policy
    from croprl.learn.random_policy import small_checkpoint

    root = tmp_path_factory.mktemp("node-parameters")
    onnx_path, _ = export_policy(small_checkpoint(root / "policy.pt", seed=3), root / "export")
    return onnx_path


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros-log"))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _ros_args(*rules: str) -> list[str]:
    return ["croprl-node", "--ros-args", *[word for rule in rules for word in ("-p", rule)]]


@pytest.mark.parametrize(
    ("rule", "parameter", "says"),
    [
        ("scan_timeout:=1e9", "scan_timeout", "must be a number in [0.15, 3] s, got 1000000000.0"),
        ("watchdog_rate:=1e-6", "watchdog_rate", "must be a number in [10, 200] Hz, got 1e-06"),
        ("min_points:=1", "min_points", "must be a whole number in [50, 7200], got 1"),
        ("min_occupied_cells:=8.0", "min_occupied_cells", "must be a whole number in [4, 900], got 8.0"),
        ("row_spacing:=abc", "row_spacing", "got the str 'abc'"),
        ("row_spacing:=.nan", "row_spacing", "must be a number in [0.3, 5] m, got nan (or < 0: not given)"),
        ("mount_height:=1", "mount_height", "the sensor is mounted at 1.00 m but the policy was trained at 0.40 m"),
        ("mount_height:=0.0", "mount_height", "must be a number in [0.15, 3] m, got 0.0"),
        ("policy:=", "policy", "'-p policy:=' gives no value (write -p policy:=/path/to/policy.onnx)"),
        ("policy", "policy", "'-p policy' gives no value"),
        ("policy:=''", "policy", "is empty"),
        ("policy:=42", "policy", "must be a string, got 42"),
        ("policy:={missing}", "policy", "no deployment JSON at"),
        ("policy:={edited}", "policy", "was edited after export"),
        ("reliable:=1", "reliable", "must be true or false, got 1"),
        ("cmd_topic:='cmd vel'", "cmd_topic", "'cmd vel' is not a topic name"),
        ("scan_timout:=0.3", "scan_timout", "the node has no such parameter (it has policy, cloud_topic"),
    ],
)
def test_a_bad_parameter_is_one_line_and_exit_code_2(policy, ros_env, tmp_path, capfd, rule, parameter, says):
    from croprl.deploy.node import main

    edited = tmp_path / "edited"
    edited.mkdir()
    (edited / policy.name).write_bytes(policy.read_bytes())
    text = policy.with_suffix(".json").read_text()
    (edited / "policy.json").write_text(text.replace('"speed": 0.563', '"speed": 0.9'))
    rule = rule.format(missing=tmp_path / "nothing.onnx", edited=edited / policy.name)
    rules = [rule] if rule.startswith("policy:=") else [f"policy:={policy}", rule]
    assert main(_ros_args(*rules)) == 2
    err = capfd.readouterr().err
    assert err.startswith(f"croprl node: {parameter}: ") and err.count("\n") == 1, err
    assert says in err, err


def test_a_parameter_rcl_cannot_parse_ends_with_a_line_naming_it(policy, ros_env, capfd):
    from croprl.deploy.node import main

    assert main(_ros_args(f"policy:={policy}", "scan_timeout:=[0.3,")) == 2
    last = capfd.readouterr().err.splitlines()[-1]  # after rcl's own log line, which it writes itself
    assert last.startswith("croprl node: scan_timeout: rcl cannot parse 'scan_timeout:=[0.3,'"), last


def test_good_parameters_make_the_node_they_say_an_int_standing_for_a_float(policy, ros_env):
    import rclpy

    from croprl.deploy.follower import WatchdogConfig
    from croprl.deploy.node import RowFollowerNode

    rules = (f"policy:={policy}", "scan_timeout:=1", "min_points:=200", "watchdog_rate:=50", "mount_height:=0.41")
    rclpy.init(args=_ros_args(*rules))
    try:
        node = RowFollowerNode()
        assert node.follower.watchdog == WatchdogConfig(scan_timeout=1.0, min_points=200)
        assert node.timer.timer_period_ns == 20_000_000
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


# ------------------------------------------------------------------------------------------------
# Inside the namespace
# ------------------------------------------------------------------------------------------------


def _loopback_up() -> None:
    """`ip link set lo up` without iproute2: SIOCSIFFLAGS on lo (a fresh namespace's lo is down)."""
    import fcntl
    import socket
    import struct

    iff_up, iff_loopback, iff_running, siocsifflags = 0x1, 0x8, 0x40, 0x8914
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        fcntl.ioctl(s, siocsifflags, struct.pack("16sH", b"lo", iff_up | iff_loopback | iff_running))


def _inside(bag: str, policy: str, out: str) -> int:
    _loopback_up()
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader
    from sensor_msgs.msg import PointCloud2

    with Reader(bag) as reader:
        raw = [data for _, _, data in reader.messages()]
    good = [deserialize_message(bytes(r), PointCloud2) for r in raw]
    empty = deserialize_message(bytes(raw[0]), PointCloud2)
    empty.width, empty.row_step, empty.data = 0, 0, []
    truncated = deserialize_message(bytes(raw[0]), PointCloud2)
    truncated.data = truncated.data[: len(truncated.data) // 2]
    sequence = good[:GOOD_BEFORE] + [empty, truncated] + good[GOOD_BEFORE:]

    log = Path(out).with_suffix(".node.log")
    node_cmd = [sys.executable, "-m", "croprl.deploy.node", "--ros-args", "-p", f"policy:={policy}"]
    node_cmd += ["-p", "reliable:=true", "-p", f"scan_timeout:={SCAN_TIMEOUT}"]
    with open(log, "w") as log_file:
        node = subprocess.Popen(node_cmd, stdout=log_file, stderr=subprocess.STDOUT)
    rclpy.init()
    test = rclpy.create_node("croprl_test_publisher")
    replies: list[tuple[float, float, float]] = []
    test.create_subscription(
        Twist, "/cmd_vel", lambda m: replies.append((time.monotonic(), m.linear.x, m.angular.z)), 50
    )
    publisher = test.create_publisher(
        PointCloud2, "/velodyne_points", QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    )

    def wait_for(condition, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(test, timeout_sec=0.05)
            found = condition()
            if found is not None:
                return found
            if node.poll() is not None:
                raise RuntimeError(f"the node exited ({node.returncode}) while waiting for {what}:\n{log.read_text()}")
        raise TimeoutError(f"no {what} within {timeout} s:\n{log.read_text()}")

    def next_reply(since: int, moving: bool):
        def find():
            for k in range(since, len(replies)):
                if (replies[k][1] > 0) == moving:
                    return k
            return None

        return find

    wait_for(lambda: True if publisher.get_subscription_count() and replies else None, 60, "discovery")
    answers = []
    for k, msg in enumerate(sequence):
        start = len(replies)
        publisher.publish(msg)
        moving = not (GOOD_BEFORE <= k < GOOD_BEFORE + 2)
        at = wait_for(next_reply(start, moving), 20, f"reply to scan {k}")
        answers.append(list(replies[at][1:]))
    last = replies[-1][0]
    stop_at = wait_for(next_reply(len(replies), moving=False), SCAN_TIMEOUT + 10, "watchdog stop")
    alive = node.poll() is None
    node.send_signal(2)  # SIGINT: a clean shutdown
    code = node.wait(timeout=20)
    test.destroy_node()
    rclpy.shutdown()
    result = {
        "replies": answers,
        "watchdog_stop_after_s": replies[stop_at][0] - last,
        "node_alive": alive,
        "node_exit": code,
        "node_log": log.read_text(),
    }
    Path(out).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(_inside(*sys.argv[1:4]))
