"""The low-level controller between the policy and the wheels, as on the TerraSentia's embedded board.

The policy commands (v, omega). A skid-steer base mapped open loop (wheel speeds from the unicycle
model) turns at only about half the commanded yaw rate, because the wheels scrub sideways (SPEC.md,
measured in MuJoCo). So the board closes a PI loop around the gyro's yaw rate: the yaw rate it asks
the wheels for is the command plus kp * error plus ki * the error's integral, and per-side wheel
speed setpoints follow from the unicycle model; each wheel's velocity servo (a MuJoCo actuator)
tracks its setpoint. Open loop, a skid-steer base in a turn also drives faster than its mean wheel
speed (the wheels scrub unevenly), +12 % at 1.2 rad/s in MuJoCo; the batched simulator holds
v = 0.563 m/s, so a second PI loop holds the measured ground speed (a velocimeter: on a real robot,
GNSS or visual odometry) at the command. `speed_loop=False` leaves speed to wheel odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ServoConfig:
    rate: float = 100.0  # Hz, the embedded loop's rate
    kp: float = 1.0  # proportional gain on the yaw-rate error (dimensionless)
    ki: float = 12.0  # 1/s, integral gain on the yaw-rate error
    reference_max: float = 8.0  # rad/s, clamp on the yaw rate asked of the wheels (anti-windup)
    speed_loop: bool = True  # also close a PI loop on the measured forward speed
    kp_speed: float = 1.0  # proportional gain on the speed error (dimensionless)
    ki_speed: float = 5.0  # 1/s, integral gain on the speed error

    def __post_init__(self):
        for name in ("rate", "reference_max"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"ServoConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("kp", "ki", "kp_speed", "ki_speed"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"ServoConfig.{name} must be a finite number >= 0, got {value!r}")


class YawRateServo:
    """PI yaw-rate loop and unicycle wheel mapping for one robot; `closed=False` maps open loop."""

    def __init__(self, cfg: ServoConfig, wheel_radius: float, track: float, closed: bool = True):
        self.cfg, self.radius, self.track, self.closed = cfg, wheel_radius, track, closed
        self.integral = 0.0
        self.speed_integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0
        self.speed_integral = 0.0

    def wheel_speeds(
        self, speed: float, omega_cmd: float, omega_measured: float, speed_measured: float, dt: float
    ) -> tuple[float, float]:
        """(left, right) wheel angular velocity setpoints (rad/s) for the commanded (v, omega)."""
        reference, forward = omega_cmd, speed
        cfg = self.cfg
        if self.closed and cfg.speed_loop:
            error = speed - speed_measured
            self.speed_integral += error * dt
            forward = speed + cfg.kp_speed * error + cfg.ki_speed * self.speed_integral
        if self.closed:
            error = omega_cmd - omega_measured
            integral = self.integral + error * dt
            reference = omega_cmd + cfg.kp * error + cfg.ki * integral
            if abs(reference) <= cfg.reference_max:  # conditional integration: no wind-up at the clamp
                self.integral = integral
            reference = max(-cfg.reference_max, min(cfg.reference_max, reference))
        half = 0.5 * self.track * reference
        return (forward - half) / self.radius, (forward + half) / self.radius
