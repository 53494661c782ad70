"""Why the robot stopped: a short machine-readable code and a sentence for the person reading the log.

Every stop the runtime makes says `code: what was wrong`, so that a log, `croprl replay`'s CSV
(its `stop_code` column) and a test can all tell the causes apart without parsing prose, and a
person still reads what to fix.
"""

from __future__ import annotations

NO_SCAN_YET = "no_scan_yet"  # nothing usable has arrived since the start (or a reset)
BAD_STAMP = "bad_stamp"  # a stamp that is not a finite number, or a missing one after stamped scans
STALE_STAMP = "stale_stamp"  # a stamp not after the newest one seen: repeated, or going backwards
SCAN_TIMEOUT = "scan_timeout"  # the watchdog: no usable scan within scan_timeout
CLOCK_MISMATCH = "clock_mismatch"  # check(now) on a clock behind the scans' stamps: not one clock
MALFORMED_SCAN = "malformed_scan"  # not an (N, 3) float array or a cloud with x, y, z
NO_POINTS = "no_points"  # no finite return at all
SENSOR_MISMATCH = "sensor_mismatch"  # rings or elevations that are not the policy's sensor's
RING_MISMATCH = "ring_mismatch"  # a ring field numbering lasers differently from their elevations
PARTIAL_REVOLUTION = "partial_revolution"  # the returns do not go round the sensor
FEW_POINTS = "few_points"  # too few returns on the policy's channels
NO_GROUND = "no_ground"  # the ground is not seen, and was not seen recently enough
MOUNT_HEIGHT = "mount_height"  # the ground is not where the policy's mount height puts it
MOUNT_TILT = "mount_tilt"  # the ground is tilted more than the robot may lean: a tilted mount, or a slope
SPARSE_ROW_MAP = "sparse_row_map"  # a row map with too little in it to steer by
ONE_SIDED_CORRIDOR = "one_sided_corridor"  # plants on one side of the corridor only, for longer than a gap
POLICY_OUTPUT = "policy_output"  # the model returned NaN or inf
UNDECODABLE = "undecodable_cloud"  # a PointCloud2 that does not decode (set by the node and replay)
INTERNAL_ERROR = "internal_error"  # a bug: the robot stops, the node lives on

CODES = (
    NO_SCAN_YET, BAD_STAMP, STALE_STAMP, SCAN_TIMEOUT, CLOCK_MISMATCH, MALFORMED_SCAN, NO_POINTS,
    SENSOR_MISMATCH, RING_MISMATCH, PARTIAL_REVOLUTION, FEW_POINTS, NO_GROUND, MOUNT_HEIGHT, MOUNT_TILT,
    SPARSE_ROW_MAP, ONE_SIDED_CORRIDOR, POLICY_OUTPUT, UNDECODABLE, INTERNAL_ERROR,
)  # fmt: skip


class ScanError(ValueError):
    """A scan the robot must not drive on; `code` names the check it failed, str() is `code: message`."""

    def __init__(self, code: str, message: str):
        if code not in CODES:
            raise ValueError(f"unknown stop code {code!r}")
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


def code_of(reason: str | None) -> str | None:
    """The code a stop reason starts with (None for no stop)."""
    if reason is None:
        return None
    code = reason.partition(":")[0]
    return code if code in CODES else INTERNAL_ERROR
