"""RowFollower: one LiDAR scan in, one (v, omega) command out, with NumPy and onnxruntime only.

Per scan: the policy's channels (by ring in its sensor's numbering, checked by elevation; by elevation
where the scan has no ring field), the returns in its mount's sector -> the training row map
(`croprl.rowmap.row_map`, the very code the simulator's kernel shares) -> the history of tau maps,
oldest first (then the last action, for a policy that reads it) -> the exported policy ->
omega = clip(a, -1, 1) * omega_max at the trained speed.

The robot never drives on a scan it cannot trust. A scan stops it (the command (0, 0), and
`stop_reason` = "code: why", codes in `croprl.deploy.reasons`) when its stamp is not finite or not
after the newest one, it is not an array of points, it holds no returns, its rings or elevations
are not the policy's sensor's, it does not go round the revolution, too few of its points are on
the policy's channels, its ground is not where the policy's mount height puts it (or has not been
seen for `ground.grace_scans` scans), its row map holds too little to steer by or has shown plants on
one side of the corridor only for longer than `corridor.grace_scans` scans (`croprl.deploy.corridor`;
off with `require_both_rows=False` for a policy trained for such corridors), or the model returns
NaN. `check(now)` stops it when no usable scan has arrived for `scan_timeout`, or when `now` comes
from a clock behind the stamps. After any stop, or a gap in the stamps, the history starts again
from the next map, as an episode does in training: a stale history would describe where the robot was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from croprl.deploy import config as deploy_config
from croprl.deploy.channels import ChannelTable, policy_points, read_channels
from croprl.deploy.config import DeployConfig, DeployConfigError, find_config
from croprl.deploy.corridor import SIDES, CorridorBounds, CorridorCheck
from croprl.deploy.coverage import describe_gap, sectors_filled, sectors_seen
from croprl.deploy.ground import Ground, measure_ground
from croprl.deploy.pointcloud2 import CloudError, xyz_ring
from croprl.deploy.reasons import (
    CODES,
    FEW_POINTS,
    INTERNAL_ERROR,
    MALFORMED_SCAN,
    MOUNT_HEIGHT,
    MOUNT_TILT,
    NO_GROUND,
    ONE_SIDED_CORRIDOR,
    PARTIAL_REVOLUTION,
    POLICY_OUTPUT,
    SPARSE_ROW_MAP,
    UNDECODABLE,
    ScanError,
    code_of,
)
from croprl.deploy.watchdog import Stamps, WatchdogConfig
from croprl.policy_io import FrameHistory, actor_input, omega_of_action
from croprl.rowmap import row_map
from croprl.world.lidar import in_sector, sector_width

__all__ = ["STOP", "Command", "CorridorCheck", "RowFollower", "ScanReport", "WatchdogConfig"]


class Command(NamedTuple):
    v: float  # m/s, forward speed
    omega: float  # rad/s, yaw rate (counter-clockwise positive)


STOP = Command(0.0, 0.0)


@dataclass(frozen=True)
class ScanReport:
    row_map: np.ndarray  # (cells_x, cells_y) float32
    ground: Ground | None  # None: too little ground seen to measure it
    coverage: float  # share of the azimuth sectors the policy's sensor sees (its sector_deg) with a return
    occupied_cells: int  # row-map cells with anything in them
    corridor_cells: tuple[int, int] | None = None  # occupied (right, left) in the corridor check's window; None: off


def _session(model: Path, threads: int):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads  # one core: the robot has other work
    options.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime raises its own exception types for unreadable graphs
        raise DeployConfigError(f"{model} is not a loadable ONNX model ({type(error).__name__}: {error})") from error


class RowFollower:
    def __init__(
        self,
        policy: str | Path,
        watchdog: WatchdogConfig | None = None,  # None: WatchdogConfig()
        threads: int = 1,
        mount_height: float | None = None,  # m, this robot's sensor height, checked against training's at once
        # m, the field's row spacing (a farm setting): needed by a policy whose row map is in units of it
        row_spacing: float | None = None,
        # stop where the row map shows plants on one side only. None: as the policy says (on, unless its
        # policy.json says it was trained in such corridors); False is refused for a policy that was not
        require_both_rows: bool | None = None,
        corridor: CorridorCheck | None = None,  # its thresholds; None: CorridorCheck()
    ):
        watchdog = WatchdogConfig() if watchdog is None else watchdog
        if not isinstance(watchdog, WatchdogConfig):
            raise DeployConfigError(f"watchdog must be a WatchdogConfig, got {type(watchdog).__name__}")
        if not (isinstance(threads, int) and not isinstance(threads, bool) and threads >= 1):
            raise DeployConfigError(f"threads must be a whole number >= 1, got {threads!r}")
        self.config, self.model_path = find_config(policy)
        self.watchdog = watchdog
        cfg = self.config
        self._check_mount(cfg, mount_height)
        self.row_spacing = _check_row_spacing(cfg, row_spacing)
        self._corridor = _corridor_bounds(cfg, require_both_rows, corridor)
        self.session = _session(self.model_path, threads)
        self._check_model(cfg)
        self._input = self.session.get_inputs()[0].name
        self._channels = ChannelTable.of(cfg.sensor)  # the policy's table, its ring numbering, its units' spread
        self._seen = sectors_seen(watchdog.coverage.sectors, cfg.sensor.sector_deg)
        self._frames: FrameHistory | None = None  # one robot's row-map history: the simulator's own code
        self._stamps = Stamps(watchdog.scan_timeout)
        self._since_ground: int | None = None  # scans since the ground was last measured in tolerance
        self.last_map: np.ndarray | None = None
        self.last_action: float | None = None
        self.last_report: ScanReport | None = None  # what the last scan's checks measured (None if refused early)
        self.stop_reason: str | None = "no_scan_yet: no scan yet"
        self.scans = 0

    @property
    def last_stamp(self) -> float | None:
        """Stamp of the last usable scan."""
        return self._stamps.last_usable

    @property
    def stop_code(self) -> str | None:
        """The code `stop_reason` starts with (`croprl.deploy.reasons`), None while driving."""
        return code_of(self.stop_reason)

    def _check_mount(self, cfg: DeployConfig, mount_height: float | None) -> None:
        ground = self.watchdog.ground
        if not ground.rings(cfg.sensor.elevations_deg)[:-1].any():
            raise DeployConfigError(
                f"the policy's sensor has no ring pointing more than {ground.max_tilt_deg + 1:g} deg down "
                f"(elevations {list(cfg.sensor.elevations_deg)}): the mount-height check cannot see the ground"
            )
        if mount_height is None:
            return
        mount_height = deploy_config.MOUNT_HEIGHT.check("mount_height", mount_height)  # as the node bounds it
        if abs(mount_height - cfg.sensor.mount_height) > ground.tolerance:
            raise DeployConfigError(
                f"the sensor is mounted at {mount_height:.2f} m but the policy was trained at "
                f"{cfg.sensor.mount_height:.2f} m (tolerance {ground.tolerance:g} m): its row maps' height band "
                "would differ"
            )

    def _check_model(self, cfg: DeployConfig) -> None:
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            raise DeployConfigError(
                f"{self.model_path}: expected one input and one output, got {len(inputs)}, {len(outputs)}"
            )
        width, out = inputs[0].shape[-1], outputs[0].shape[-1]
        if len(inputs[0].shape) != 2 or width != cfg.observation_size:
            raise DeployConfigError(
                f"{self.model_path} takes input {inputs[0].shape}, the JSON describes (batch, {cfg.observation_size})"
            )
        if out != 1:
            raise DeployConfigError(f"{self.model_path} outputs {outputs[0].shape}, expected (batch, 1): one yaw rate")

    # -- the pipeline -------------------------------------------------------------------------

    def inspect(self, points, ring=None) -> ScanReport:
        """One scan through every check that needs nothing but the scan; ScanError for the first it fails."""
        cfg, dog = self.config, self.watchdog
        xyz, ring = _coordinates(points, ring)
        channels = read_channels(xyz, ring, self._channels, dog.channel_check)
        channel, origin = channels.channel, channels.origin
        if origin.height != 0.0:  # from where the simulator casts: the beams' height (ouster-ros' sensor frame)
            xyz = xyz - np.array([0.0, 0.0, origin.height], dtype=xyz.dtype)
        sector = cfg.sensor.sector_deg
        if sector_width(sector) < 360.0:  # what the mount hid in training is not read here either
            with np.errstate(invalid="ignore"):
                azimuth = np.degrees(np.arctan2(xyz[:, 1].astype(np.float64), xyz[:, 0].astype(np.float64)))
            channel = np.where(in_sector(azimuth, sector), channel, -1)
        seen = self._seen
        filled = sectors_filled(xyz, channel >= 0, dog.coverage.sectors, seen)  # the sensor's own returns only
        coverage = float(np.count_nonzero(filled & seen)) / np.count_nonzero(seen)
        if coverage < dog.coverage.min_coverage:
            where = (
                "of the revolution ("
                if sector_width(sector) >= 360.0
                else f"of the policy's sector (azimuth {sector[0]:+g} to {sector[1]:+g} deg: "
            )
            raise ScanError(
                PARTIAL_REVOLUTION,
                f"returns in {coverage:.0%} {where}{np.count_nonzero(filled & seen)} of {np.count_nonzero(seen)} "
                f"sectors; {describe_gap(filled | ~seen)}), fewer than {dog.coverage.min_coverage:.0%}: a partial scan",
            )
        selected = policy_points(xyz, channel, len(cfg.sensor.elevations_deg), cfg.sensor.rings, cfg.sensor.min_range)
        if len(selected) < dog.min_points:
            raise ScanError(
                FEW_POINTS,
                f"only {len(selected)} points on the policy's channels (fewer than {dog.min_points}): "
                "a partial or broken scan",
            )
        ground = measure_ground(xyz, channel, cfg.sensor.elevations_deg, dog.ground)
        if ground is not None and ground.tilt_deg > dog.ground.max_tilt_deg:
            raise ScanError(
                MOUNT_TILT,
                f"the ground ({ground.returns} returns) is tilted {ground.tilt_deg:.1f} deg from the sensor's level, "
                f"more than max_tilt_deg = {dog.ground.max_tilt_deg:g}: a tilted mount, or a slope the policy "
                "never saw",
            )
        if ground is not None and abs(ground.height - cfg.sensor.mount_height) > dog.ground.tolerance:
            raise ScanError(
                MOUNT_HEIGHT,
                f"the ground ({ground.returns} returns, tilted {ground.tilt_deg:.1f} deg) puts the sensor "
                f"{ground.height:.3f} m above it, the policy was trained at {cfg.sensor.mount_height:.2f} m "
                f"(tolerance {dog.ground.tolerance:g} m): mount the sensor at the trained height",
            )
        frame = row_map(selected, cfg.row_map, self.row_spacing)
        occupied = int(np.count_nonzero(frame))
        if occupied < dog.min_occupied_cells:
            raise ScanError(
                SPARSE_ROW_MAP,
                f"the row map has {occupied} occupied cells, fewer than {dog.min_occupied_cells}: "
                "no rows within its window to steer by",
            )
        sides = None if self._corridor is None else self._corridor.window.sides(frame)
        return ScanReport(frame, ground, coverage, occupied, sides)

    def preprocess(self, points, ring=None) -> np.ndarray:
        """One scan -> its row map (cells_x, cells_y) float32; ScanError if it cannot be used."""
        return self.inspect(points, ring).row_map

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The policy's mean actions for (batch, observation_size) float32 observations."""
        return self.session.run(None, {self._input: np.ascontiguousarray(observation, dtype=np.float32)})[0]

    def step(self, points, ring=None, stamp: float | None = None) -> Command:
        """The command for one scan: (v, omega), or STOP with `stop_reason` saying why."""
        try:
            return self._step(points, ring, stamp)
        except ScanError as error:
            if error.code in (MOUNT_HEIGHT, MOUNT_TILT):
                self._since_ground = None  # a ground seen elsewhere overrules the last good one
            return self._stop(str(error))
        except Exception as error:  # a bug, or an input no check foresaw: the robot stops, the caller lives on
            return self._stop(f"{INTERNAL_ERROR}: {type(error).__name__}: {error}")

    def _step(self, points, ring, stamp) -> Command:
        if self._since_ground is not None:
            self._since_ground += 1
        if self._corridor is not None:
            self._corridor.tick()
        stamp = self._stamps.admit(stamp)
        self.last_report = None
        report = self.inspect(points, ring)
        self.last_report = report
        self._judge_ground(report.ground)
        self._judge_corridor(report.corridor_cells)
        if self._frames is None or self._stamps.gap(stamp):
            self._frames = FrameHistory.filled(report.row_map[None], self.config.history)  # as after a reset
            in_flight = 0.0  # a fresh history follows a stop: the robot was commanded omega = 0
        else:
            self._frames.push(report.row_map[None])
            in_flight = self.last_action
        last = np.array([in_flight]) if self.config.last_command else None
        action = float(self.act(actor_input(self._frames.frames, last))[0, 0])
        if not math.isfinite(action):
            raise ScanError(POLICY_OUTPUT, f"the policy returned {action} (a corrupt model?)")
        self._stamps.used(stamp)
        self.last_map, self.last_action = report.row_map, action
        self.stop_reason = None
        self.scans += 1
        return Command(self.config.speed, float(omega_of_action(action, self.config.omega_max)))

    def _judge_ground(self, ground: Ground | None) -> None:
        """A scan that sees the ground in tolerance renews the check; one that sees none may lean on a
        recent one for `grace_scans` (leaves over the corridor, a dip); past that, or from the start, stop."""
        if ground is not None:
            self._since_ground = 0
            return
        grace = self.watchdog.ground.grace_scans
        if self._since_ground is None or self._since_ground > grace:
            since = "since the start" if self._since_ground is None else f"for {self._since_ground} scans"
            raise ScanError(
                NO_GROUND,
                f"too little ground seen to check the sensor's height {since} (fewer than "
                f"{self.watchdog.ground.min_returns} returns on a plane with none below it from the downward rings; "
                f"grace {grace} scans): the robot does not drive on a mount it cannot check",
            )

    def _judge_corridor(self, cells: tuple[int, int] | None) -> None:
        """Stop once a side of the corridor has shown no plant for more than `grace_scans` scans."""
        if self._corridor is None:
            return
        side = self._corridor.judge(cells)
        if side is None:
            return
        check = self._corridor.check
        scale = float(self.config.row_map.lateral_scale(self.row_spacing))  # the map's metres are the field's
        raise ScanError(
            ONE_SIDED_CORRIDOR,
            f"no plant on the {SIDES[side]} of the corridor for {self._corridor.unseen[side]} scans (occupied cells "
            f"right/left {cells[0]}/{cells[1]} within {check.ahead:g} m ahead, {check.margin * scale:.2f}-"
            f"{check.reach * scale:.2f} m to each side; fewer than {check.min_cells} for more than grace_scans = "
            f"{check.grace_scans}): an outer lane or a missing row, which the policy was not trained for "
            "(a policy trained for it says one_sided_corridors in its policy.json)",
        )

    def check(self, now: float) -> Command | None:
        """The watchdog's tick: STOP if no usable scan arrived within scan_timeout of `now`, else None."""
        reason = self._stamps.check(now)
        return None if reason is None else self._stop(reason)  # one wording while it lasts: a node logs it once

    @property
    def history(self) -> np.ndarray | None:
        """(tau, cells_x, cells_y) float32, the row maps the policy reads, oldest first; None after a stop."""
        return None if self._frames is None else self._frames.frames[0]

    def reset(self) -> None:
        """Forget everything scans taught: history, stamps, the ground check (a new run, a new clock)."""
        self._frames, self._since_ground = None, None
        self._stamps.reset()
        if self._corridor is not None:
            self._corridor.reset()

    def stop(self, reason: str, code: str = UNDECODABLE) -> Command:
        """Stop for a reason found outside the follower (a message that did not decode, say)."""
        return self._stop(reason if reason.partition(":")[0] in CODES else f"{code}: {reason}")

    def _stop(self, reason: str) -> Command:
        self.stop_reason = reason
        self._frames = None  # the next usable scan starts a fresh history
        return STOP


def _check_row_spacing(cfg: DeployConfig, row_spacing: float | None) -> float | None:
    """The row spacing the follower draws its maps at; a clear error for a policy that needs one and
    was not given it, or for one that is not a distance."""
    if row_spacing is not None:
        row_spacing = deploy_config.ROW_SPACING.check("row_spacing", row_spacing)
    if cfg.row_map.per_row_spacing and row_spacing is None:
        raise DeployConfigError(
            f"this policy reads row maps in units of the row spacing (trained at {cfg.row_map.spacing_reference:g} m "
            "as one unit): give the field's row spacing (RowFollower(row_spacing=...), the node's row_spacing "
            "parameter, --row-spacing)"
        )
    return float(row_spacing) if row_spacing is not None else None


def _corridor_bounds(cfg: DeployConfig, require: bool, check: CorridorCheck | None) -> CorridorBounds | None:
    """The corridor check's memory, or None where it is off; DeployConfigError for options that are not
    a yes or no and a CorridorCheck, or a row map that does not hold the check's window."""
    if require is None:
        require = not cfg.one_sided_corridors
    if not isinstance(require, bool):
        raise DeployConfigError(f"require_both_rows must be True or False, got {require!r}")
    if not require and not cfg.one_sided_corridors:
        # a safety check is switched off only for the policy it does not fit, never for one it protects
        raise DeployConfigError(
            "require_both_rows=False: this policy was not trained in corridors bounded on one side only "
            "(its policy.json says one_sided_corridors: false), so the robot stops there"
        )
    check = CorridorCheck() if check is None else check
    if not isinstance(check, CorridorCheck):
        raise DeployConfigError(f"corridor must be a CorridorCheck, got {type(check).__name__}")
    return CorridorBounds(check, cfg.row_map) if require else None


def _coordinates(points, ring) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, 3) float coordinates and rings from an (N, 3) array or a structured array with x, y, z (, ring)."""
    if not isinstance(points, np.ndarray):
        raise ScanError(MALFORMED_SCAN, f"a scan must be a NumPy array, got {type(points).__name__}")
    if points.dtype.names is not None:
        try:
            xyz, ring_field = xyz_ring(points.reshape(-1))
        except CloudError as error:
            raise ScanError(MALFORMED_SCAN, str(error)) from error
        ring = ring_field if ring is None else ring
    else:
        if points.ndim != 2 or points.shape[1] != 3:
            raise ScanError(MALFORMED_SCAN, f"a scan must have shape (N, 3), got {points.shape}")
        if not np.issubdtype(points.dtype, np.floating):
            raise ScanError(MALFORMED_SCAN, f"scan coordinates must be floating point, got {points.dtype}")
        xyz = points
    if ring is not None:
        ring = np.asarray(ring)
        if ring.shape != (len(xyz),) or not np.issubdtype(ring.dtype, np.integer):
            raise ScanError(
                MALFORMED_SCAN, f"ring must be {len(xyz)} integers, one per point, got {ring.dtype} {ring.shape}"
            )
    return xyz, ring
