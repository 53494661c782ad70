"""The watchdog cannot be switched off: stamps, clocks and limits that a careless caller or a faulty
driver hands the follower stop the robot (or refuse to build it), and the watchdog keeps working after."""

from __future__ import annotations

import math

import numpy as np
import pytest

from croprl.deploy import STOP, DeployConfigError, RowFollower, WatchdogConfig
from croprl.deploy.channels import BOUNDS as CHANNEL_BOUNDS
from croprl.deploy.channels import ChannelCheck
from croprl.deploy.coverage import BOUNDS as COVERAGE_BOUNDS
from croprl.deploy.coverage import CoverageCheck
from croprl.deploy.ground import BOUNDS as GROUND_BOUNDS
from croprl.deploy.ground import GroundCheck
from croprl.deploy.watchdog import BOUNDS as WATCHDOG_BOUNDS
from deploy_support import recording

SPEED = 0.563
TIMEOUT = 0.3
BOUNDS = {
    WatchdogConfig: WATCHDOG_BOUNDS,
    GroundCheck: GROUND_BOUNDS,
    ChannelCheck: CHANNEL_BOUNDS,
    CoverageCheck: COVERAGE_BOUNDS,
}


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return recording(tmp_path_factory)


@pytest.fixture
def follower(rec):
    return RowFollower(rec.onnx_path, WatchdogConfig(scan_timeout=TIMEOUT))


def _cloud(rec, k: int):
    return rec.scans[k % len(rec.scans)].cloud


def _still_watching(follower, rec, last_good: float) -> None:
    """After whatever came before, silence is still met by a stop, and a good scan still drives."""
    assert follower.check(last_good + TIMEOUT + 0.05) == STOP
    assert follower.stop_code in ("scan_timeout", "no_scan_yet")
    later = max(last_good, follower._stamps.newest or last_good) + 1.0
    assert follower.step(_cloud(rec, 7), stamp=later).v == SPEED, follower.stop_reason
    assert follower.check(later + 0.1) is None
    assert follower.check(later + TIMEOUT + 0.05) == STOP


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, np.float64("nan"), np.float32("inf")])
def test_a_non_finite_stamp_stops_and_the_watchdog_keeps_working(rec, follower, bad):
    assert follower.step(_cloud(rec, 0), stamp=10.0).v == SPEED
    assert follower.step(_cloud(rec, 1), stamp=bad) == STOP
    assert follower.stop_code == "bad_stamp" and "finite" in follower.stop_reason
    assert follower.history is None
    _still_watching(follower, rec, last_good=10.0)


@pytest.mark.parametrize("bad", ["10.1", b"10.1", True, [10.1], np.array([10.1]), object(), 1j])
def test_a_stamp_that_is_not_a_number_of_seconds_stops(rec, follower, bad):
    assert follower.step(_cloud(rec, 0), stamp=10.0).v == SPEED
    assert follower.step(_cloud(rec, 1), stamp=bad) == STOP
    assert follower.stop_code == "bad_stamp", follower.stop_reason
    _still_watching(follower, rec, last_good=10.0)


def test_a_repeated_stamp_stops_every_time_not_every_other_time(rec, follower):
    assert follower.step(_cloud(rec, 0), stamp=10.0).v == SPEED
    for k in range(1, 6):
        assert follower.step(_cloud(rec, k), stamp=10.0) == STOP, k  # a stop does not forget the stamp
        assert follower.stop_code == "stale_stamp"
    assert follower.step(_cloud(rec, 6), stamp=10.1).v == SPEED
    assert np.array_equal(follower.history[0], follower.history[-1])  # after the stops: a fresh history


def test_stamps_going_backwards_stop_until_they_pass_the_newest(rec, follower):
    for k, stamp in enumerate((10.0, 10.1, 10.2)):
        assert follower.step(_cloud(rec, k), stamp=stamp).v == SPEED
    for k, stamp in enumerate((10.15, 9.0, 10.2, -1.0)):
        assert follower.step(_cloud(rec, k), stamp=stamp) == STOP and follower.stop_code == "stale_stamp"
    assert follower.step(_cloud(rec, 4), stamp=10.25).v == SPEED


def test_float32_epoch_stamps_repeat_and_stop_with_a_hint(rec, follower):
    stamps = np.float32(1.7e9) + np.arange(5, dtype=np.float32) * np.float32(0.1)  # 128 s apart at best: all equal
    assert len(set(stamps.tolist())) == 1
    assert follower.step(_cloud(rec, 0), stamp=stamps[0]).v == SPEED
    for k in range(1, 5):
        assert follower.step(_cloud(rec, k), stamp=stamps[k]) == STOP
        assert follower.stop_code == "stale_stamp" and "float32" in follower.stop_reason


def test_stamps_on_one_clock_and_check_on_another_stop(rec, follower):
    epoch = 1.7e9
    assert follower.step(_cloud(rec, 0), stamp=epoch).v == SPEED
    assert follower.check(now=1234.5) == STOP  # a monotonic clock: before every stamp, by decades
    assert follower.stop_code == "clock_mismatch" and "one clock" in follower.stop_reason
    assert follower.step(_cloud(rec, 1), stamp=epoch + 0.1).v == SPEED
    assert follower.check(now=epoch + 0.15) is None  # the same clock: fresh
    assert follower.check(now=epoch - 0.1) is None  # a little behind (the driver stamps at the revolution's end)


@pytest.mark.parametrize("now", [math.nan, math.inf, "now", None])
def test_a_clock_reading_that_is_not_a_number_stops(rec, follower, now):
    assert follower.step(_cloud(rec, 0), stamp=10.0).v == SPEED
    assert follower.check(now) == STOP and follower.stop_code == "clock_mismatch"
    assert follower.check(10.1) is None and follower.step(_cloud(rec, 1), stamp=10.1).v == SPEED


def test_stamped_and_unstamped_scans_do_not_mix(rec, follower):
    assert follower.step(_cloud(rec, 0), stamp=10.0).v == SPEED
    assert follower.step(_cloud(rec, 1)) == STOP and follower.stop_code == "bad_stamp"
    other = RowFollower(rec.onnx_path)
    assert other.step(_cloud(rec, 0)).v == SPEED
    assert other.step(_cloud(rec, 1), stamp=10.0) == STOP and other.stop_code == "bad_stamp"
    assert other.check(now=10.0) == STOP and "without stamps" in other.stop_reason  # nothing to time them by


def test_reset_forgets_the_stamps_a_new_run_starts_from(rec, follower):
    assert follower.step(_cloud(rec, 0), stamp=500.0).v == SPEED
    follower.reset()
    assert follower.step(_cloud(rec, 1), stamp=1.0).v == SPEED


@pytest.mark.parametrize(
    ("kind", "name", "value"),
    [
        (WatchdogConfig, "scan_timeout", 1e9),  # check(86401) would never stop
        (WatchdogConfig, "scan_timeout", 0.05),  # shorter than a revolution: every scan a fresh history
        (WatchdogConfig, "scan_timeout", math.nan),
        (WatchdogConfig, "scan_timeout", math.inf),
        (WatchdogConfig, "scan_timeout", 0.0),
        (WatchdogConfig, "scan_timeout", -0.3),
        (WatchdogConfig, "scan_timeout", "0.3"),
        (WatchdogConfig, "scan_timeout", True),
        (WatchdogConfig, "min_points", 0),
        (WatchdogConfig, "min_points", 1),
        (WatchdogConfig, "min_points", 1.5),
        (WatchdogConfig, "min_points", 100.0),
        (WatchdogConfig, "min_points", 10**6),  # more than a revolution holds: never drives
        (WatchdogConfig, "min_occupied_cells", 0),
        (GroundCheck, "grace_scans", 10**9),  # a ground never seen again would never stop the robot
        (GroundCheck, "grace_scans", -1),
        (GroundCheck, "grace_scans", math.inf),
        (GroundCheck, "tolerance", 1.0),  # a 1.40 m mount would pass for the trained 0.40 m
        (GroundCheck, "tolerance", math.nan),
        (GroundCheck, "tolerance", math.inf),
        (GroundCheck, "max_tilt_deg", 90),
        (GroundCheck, "max_tilt_deg", 14),  # no VLP-16 ring would point far enough down to see the ground
        (GroundCheck, "min_returns", 0),
        (GroundCheck, "min_returns", 3),  # any three leaves make a plane
        (GroundCheck, "inlier_distance", 0.5),
        (GroundCheck, "hypotheses", 1),
        (GroundCheck, "hypotheses", 10**400),  # beyond any float: still one line, no OverflowError
        (CoverageCheck, "min_coverage", 1e-9),  # any one sector would pass for a whole revolution
        (CoverageCheck, "min_coverage", True),
        (CoverageCheck, "sectors", 2),
        (ChannelCheck, "tolerance", 0.5),  # half the spacing: a point between two channels would match both
        (ChannelCheck, "max_unmatched", 0.999),  # another sensor's scan would pass
        (ChannelCheck, "max_disagreement", 0.999),  # a mis-numbered scan would pass
    ],
)
def test_a_setting_out_of_its_bounds_is_refused_naming_them(kind, name, value):
    bounds = BOUNDS[kind][name]
    with pytest.raises(DeployConfigError) as refused:
        kind(**{name: value})
    message = str(refused.value)
    assert message.startswith(f"{kind.__name__}.{name}: must be ") and str(bounds) in message, message
    assert repr(value) in message and "\n" not in message


@pytest.mark.parametrize("kind", [WatchdogConfig, GroundCheck, ChannelCheck, CoverageCheck])
def test_every_setting_takes_the_ends_of_its_bounds(kind):
    for name, bounds in BOUNDS[kind].items():
        for end in (bounds.low, bounds.high):
            assert getattr(kind(**{name: end}), name) == end


def test_silence_of_a_day_stops_at_the_longest_timeout(rec):
    longest = WatchdogConfig(scan_timeout=3.0)
    for start in (10.0, 1.7e9):  # a monotonic clock and the driver's epoch clock
        follower = RowFollower(rec.onnx_path, longest)
        assert follower.step(_cloud(rec, 0), stamp=start).v == SPEED
        assert follower.check(start + 2.9) is None
        assert follower.check(start + 86401) == STOP and follower.stop_code == "scan_timeout"
        assert follower.check(start + 1e12) == STOP and follower.stop_code == "scan_timeout"


@pytest.mark.parametrize(
    "make",
    [
        lambda: WatchdogConfig(ground=None),
        lambda: ChannelCheck(tolerance=math.nan),
        lambda: ChannelCheck(max_disagreement=1.0),
        lambda: ChannelCheck(max_unmatched=-0.1),
        lambda: CoverageCheck(min_coverage=math.nan),
        lambda: CoverageCheck(min_coverage=0.0),
    ],
)
def test_checks_that_could_not_fail_are_refused(make):
    with pytest.raises(ValueError):
        make()


@pytest.mark.parametrize("height", [math.nan, math.inf, -0.4, 0.0, "0.40", True, 0.45, 0.36])
def test_a_mount_height_given_at_start_is_checked(rec, height):
    with pytest.raises(DeployConfigError, match="mount"):
        RowFollower(rec.onnx_path, mount_height=height)
    assert RowFollower(rec.onnx_path, mount_height=0.42).config.sensor.mount_height == 0.40


@pytest.mark.parametrize("threads", [0, -1, 1.5, None])
def test_a_follower_without_a_thread_to_run_on_is_refused(rec, threads):
    with pytest.raises(DeployConfigError, match="threads"):
        RowFollower(rec.onnx_path, threads=threads)
