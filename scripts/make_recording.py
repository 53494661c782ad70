"""A short recording for CI's robot-install check: simulator scans as a rosbag2, and the policy that drove.

    .venv/bin/python scripts/make_recording.py OUT    # OUT/policy.onnx + .json, OUT/bag/, OUT/expected.csv

An untrained policy (croprl.learn.random_policy: nothing to train, a few seconds) drives the
simulator down a straight row; its scans are recorded as a rosbag2 in the Velodyne layout, all 16
rings (croprl.sim2robot.parity.record_sim), and what it commanded in the simulator is written beside
them, so that a robot install's `croprl replay` can be held to it (scripts/check_replay.py).
"""

import csv
import sys
from pathlib import Path

from croprl.learn.export import export_policy
from croprl.learn.random_policy import small_checkpoint
from croprl.sim2robot.parity import record_sim

SCANS = 20  # 2 s of driving; this seed's policy keeps to the straight row for 28

if len(sys.argv) != 2:
    sys.exit("usage: make_recording.py OUT")
out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
checkpoint = small_checkpoint(out / "policy.pt", seed=3, field={"amplitude": 0.0, "frequency": 1.8})
onnx_path, _ = export_policy(checkpoint, out)
record = record_sim(checkpoint, out / "bag", scans=SCANS)
with open(out / "expected.csv", "w", newline="") as handle:
    rows = csv.writer(handle)
    rows.writerow(["stamp_s", "omega_radps"])
    rows.writerows([f"{stamp:.9f}", f"{omega:.9f}"] for stamp, omega in zip(record.stamps, record.omega, strict=True))
print(f"wrote {record.bag} ({len(record.omega)} scans), {onnx_path} and {out / 'expected.csv'}")
