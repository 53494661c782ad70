"""The watchdog's limits, and the stamps it times scans by.

Stamps must be finite and strictly increasing, and that is remembered across stops: a stop that
forgot the last stamp would let a repeated stamp drive every other scan. Silence is timed from the
last usable scan; `check(now)` on a clock behind the scans' stamps cannot time anything (stamps
from the driver's epoch clock, `now` from a monotonic one), so it stops the robot instead of
waiting for a timeout that would never come.

Every limit has bounds (`BOUNDS`, the same for `WatchdogConfig` and the ROS 2 node's parameters): a
scan_timeout of 1e9 s, say, would be a watchdog that never barks. The longest allowed silence,
3 s, is 1.7 m at 0.563 m/s: still inside the 3 m the last row map saw ahead. The shortest is one and
a half revolutions at 10 Hz, since a gap longer than the timeout restarts the history: any shorter
and every scan would start a fresh one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from croprl.deploy.channels import ChannelCheck
from croprl.deploy.config import Bounds, DeployConfigError
from croprl.deploy.coverage import CoverageCheck
from croprl.deploy.ground import GroundCheck
from croprl.deploy.reasons import BAD_STAMP, CLOCK_MISMATCH, NO_SCAN_YET, SCAN_TIMEOUT, STALE_STAMP, ScanError

BOUNDS = {
    "scan_timeout": Bounds(0.15, 3.0, "s"),
    # a scan of the four middle rings has 7200 points at most: a larger minimum would never drive
    "min_points": Bounds(50, 7200, whole=True),
    "min_occupied_cells": Bounds(4, 900, whole=True),  # fewer: one plant (2-4 cells) would pass for a row
}


@dataclass(frozen=True)
class WatchdogConfig:
    scan_timeout: float = 0.3  # s, no usable scan for this long -> stop (three VLP-16 revolutions)
    min_points: int = 100  # fewer middle-channel points than this is a broken scan, not a field
    min_occupied_cells: int = 8  # row-map cells with anything in them; fewer: nothing to steer by
    channel_check: ChannelCheck = field(default_factory=ChannelCheck)
    coverage: CoverageCheck = field(default_factory=CoverageCheck)
    ground: GroundCheck = field(default_factory=GroundCheck)

    def __post_init__(self):
        for name, bounds in BOUNDS.items():
            object.__setattr__(self, name, bounds.check(f"WatchdogConfig.{name}", getattr(self, name)))
        for name, kind in (("channel_check", ChannelCheck), ("coverage", CoverageCheck), ("ground", GroundCheck)):
            if not isinstance(getattr(self, name), kind):
                raise DeployConfigError(f"WatchdogConfig.{name} must be a {kind.__name__}")


def as_time(value, what: str) -> float:
    """A stamp or clock reading as a finite float, or a ScanError naming what it was."""
    scalar = isinstance(value, int | float) or hasattr(value, "__float__") and getattr(value, "ndim", 0) == 0
    if isinstance(value, bool) or not scalar:
        raise ScanError(BAD_STAMP, f"{what} must be a number of seconds, got {type(value).__name__}")
    try:
        seconds = float(value)
    except (TypeError, ValueError, OverflowError) as error:
        raise ScanError(BAD_STAMP, f"{what} {value!r} is not a number of seconds ({error})") from None
    if not math.isfinite(seconds):
        raise ScanError(BAD_STAMP, f"{what} is {seconds}: a stamp must be a finite number of seconds")
    return seconds


class Stamps:
    """One robot's scan stamps: the newest seen (for order) and the last usable scan's (for silence)."""

    def __init__(self, timeout: float):
        self.timeout = timeout
        self.newest: float | None = None  # the newest stamp accepted, usable scan or not
        self.last_usable: float | None = None
        self.stamped: bool | None = None  # whether scans come with stamps (decided by the first)

    def admit(self, stamp) -> float | None:
        """The scan's stamp as a float (None for unstamped scans); ScanError for one the robot cannot order."""
        if stamp is None:
            if self.stamped:
                raise ScanError(BAD_STAMP, "a scan without a stamp after stamped ones: its order cannot be checked")
            self.stamped = False
            return None
        if self.stamped is False:
            raise ScanError(BAD_STAMP, "a stamped scan after unstamped ones: pass stamps always or never")
        seconds = as_time(stamp, "the scan's stamp")
        if self.newest is not None and not seconds > self.newest:
            hint = ""
            if type(stamp).__name__ == "float32":
                hint = " (a float32 stamp: at epoch time its step is 128 s; pass seconds as a float64)"
            raise ScanError(
                STALE_STAMP,
                f"scan stamp {seconds:.6f} s is not after the newest one seen ({self.newest:.6f} s): "
                f"repeated or out of order{hint}",
            )
        self.newest, self.stamped = seconds, True
        return seconds

    def gap(self, stamp: float | None) -> bool:
        """Whether `stamp` follows the last usable scan by more than the timeout (the history restarts)."""
        return stamp is not None and self.last_usable is not None and stamp - self.last_usable > self.timeout

    def used(self, stamp: float | None) -> None:
        self.last_usable = stamp

    def check(self, now) -> str | None:
        """The stop reason at clock reading `now`, or None while scans are fresh."""
        try:
            now = as_time(now, "check(now)'s clock reading")
        except ScanError as error:
            return f"{CLOCK_MISMATCH}: {error.message}"
        if self.newest is not None and now < self.newest - self.timeout:
            return (
                f"{CLOCK_MISMATCH}: check(now = {now:.3f} s) is {self.newest - now:.3f} s before the newest scan "
                f"stamp ({self.newest:.3f} s): stamps and check() must come from one clock"
            )
        if self.stamped is False:
            return f"{SCAN_TIMEOUT}: scans come without stamps, so the watchdog cannot tell how old the last one is"
        if self.last_usable is None:
            return f"{NO_SCAN_YET}: no usable scan yet (scan_timeout = {self.timeout:g} s)"
        if now - self.last_usable > self.timeout:
            return f"{SCAN_TIMEOUT}: no usable scan within scan_timeout = {self.timeout:g} s"
        return None

    def reset(self) -> None:
        self.newest = self.last_usable = self.stamped = None
