"""How the MuJoCo robot actually turns, against the batched simulator's lag / yaw-gain / slip model.

    python -m croprl.sim.physics.mujoco.turning            # the table, closed loop (the embedded servo) and open loop

For each commanded yaw rate at the nominal speed, the robot starts driving straight at speed and the
command steps to omega_cmd at t = 0; after `settle` s the steady state is averaged over `window` s:

- yaw-rate ratio = measured yaw rate / omega_cmd (croprl's `yaw_gain`);
- slip = -(sideways velocity of the footprint centre) / (v * measured yaw rate), in s (croprl's
  `slip`: lateral = -slip * v * omega, positive when the robot slides outward of the turn);
- lag = the time the yaw rate takes to reach 1 - 1/e of its steady value (croprl's `lag`, the time
  constant of a first-order response).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from croprl.sim.physics.mujoco.model import RobotModelConfig
from croprl.sim.physics.mujoco.servo import ServoConfig
from croprl.sim.physics.mujoco.vehicle import RobotTemplate
from croprl.world.robot import RobotConfig


@dataclass
class Turn:
    omega_cmd: float  # rad/s
    yaw_rate: float  # rad/s, steady
    ratio: float  # steady yaw rate / command
    slip: float  # s, -v_side / (v * yaw rate)
    speed: float  # m/s, steady forward speed
    lag: float  # s, time to 63 % of the steady yaw rate


def measure_turn(
    omega_cmd: float,
    speed: float = RobotConfig.speed,
    model: RobotModelConfig | None = None,
    servo: ServoConfig | None = None,
    closed_loop: bool = True,
    settle: float = 3.0,
    window: float = 3.0,
) -> Turn:
    """One constant-command turn on open ground (no plants)."""
    if omega_cmd == 0:
        raise ValueError("measure_turn needs a nonzero omega_cmd (the ratio divides by it)")
    template = RobotTemplate(model or RobotModelConfig(), servo or ServoConfig(), stalks=0)
    robot = template.robot()
    robot.servo.closed = closed_loop
    robot.place((0.0, 0.0, 0.0), speed)
    tick = template.steps_per_tick * template.model_cfg.timestep
    rates, sideways, forward = [], [], []
    for _ in range(round((settle + window) / tick)):
        robot.drive(speed, omega_cmd, tick)
        rates.append(robot.yaw_rate)
        vx, vy = robot.body_velocity
        forward.append(vx)
        sideways.append(vy)
    steady = slice(round(settle / tick), None)
    yaw_rate = float(np.mean(rates[steady]))
    v = float(np.mean(forward[steady]))
    side = float(np.mean(sideways[steady]))
    reached = np.nonzero(np.asarray(rates) * np.sign(yaw_rate) >= (1 - math.exp(-1)) * abs(yaw_rate))[0]
    lag = float((reached[0] + 1) * tick) if len(reached) else math.nan
    return Turn(omega_cmd, yaw_rate, yaw_rate / omega_cmd, -side / (v * yaw_rate), v, lag)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--omegas", type=float, nargs="+", default=[0.1, 0.3, 0.6, 0.9, 1.2], help="rad/s")
    parser.add_argument("--speed", type=float, default=RobotConfig.speed, help="m/s")
    args = parser.parse_args(argv)
    defaults = RobotConfig()
    print(f"batched simulator's defaults: lag {defaults.lag} s, yaw_gain {defaults.yaw_gain}, slip {defaults.slip} s")
    for closed in (True, False):
        loop = "closed loop (the embedded PI servos)" if closed else "open loop (wheel mapping only)"
        print(f"\nMuJoCo robot, {loop}, v = {args.speed} m/s")
        print("omega_cmd  yaw rate  ratio   slip (s)  speed (m/s)  lag (s)")
        turns = [measure_turn(w, args.speed, closed_loop=closed) for w in args.omegas]
        for t in turns:
            print(
                f"{t.omega_cmd:9.2f}  {t.yaw_rate:8.3f}  {t.ratio:5.3f}  {t.slip:8.4f}  {t.speed:11.3f}  {t.lag:7.2f}"
            )
        print(
            f"mean       ratio {np.mean([t.ratio for t in turns]):.3f}, slip {np.mean([t.slip for t in turns]):.4f} s,"
            f" lag {np.nanmean([t.lag for t in turns]):.2f} s"
        )


if __name__ == "__main__":
    main()
