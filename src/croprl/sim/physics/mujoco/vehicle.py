"""One robot in MuJoCo: place it, give it the plants near it, drive it one control period.

`MujocoRobot` owns an `MjModel` and `MjData` (a copy per robot: the pool's geom sizes live in the
model). A control period runs the embedded yaw-rate servo at its rate and MuJoCo at its timestep, and
checks MuJoCo's contacts after every MuJoCo step: the first contact between the chassis and a plant
geom is the collision, and the robot stops there (as in croprl's simulator, where a robot that touches
a plant stops where it touched).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from croprl.sim.physics.mujoco.model import PARK_Z, RobotModelConfig, world_xml
from croprl.sim.physics.mujoco.require import require_mujoco
from croprl.sim.physics.mujoco.servo import ServoConfig, YawRateServo

WHEELS = ("front_left", "front_right", "rear_left", "rear_right")


class RobotTemplate:
    """The compiled world (robot + plant pool) and the robot's resting state, built once per run."""

    def __init__(self, model_cfg: RobotModelConfig, servo_cfg: ServoConfig, stalks: int, leaves: int = 0):
        mujoco = require_mujoco()
        self.model_cfg, self.servo_cfg, self.stalks, self.leaves = model_cfg, servo_cfg, stalks, leaves
        self.model = mujoco.MjModel.from_xml_string(world_xml(model_cfg, stalks, leaves))
        name = mujoco.mj_name2id
        geom, body = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY
        self.stalk_geoms = np.array([name(self.model, geom, f"stalk{i}") for i in range(stalks)], dtype=np.int64)
        self.leaf_geoms = np.array([name(self.model, geom, f"leaf{i}") for i in range(leaves)], dtype=np.int64)
        self.stalk_mocap = np.array(
            [self.model.body_mocapid[name(self.model, body, f"stalk{i}")] for i in range(stalks)], dtype=np.int64
        )
        self.leaf_mocap = np.array(
            [self.model.body_mocapid[name(self.model, body, f"leaf{i}")] for i in range(leaves)], dtype=np.int64
        )
        self.axles = np.array(
            [self.model.jnt_dofadr[name(self.model, mujoco.mjtObj.mjOBJ_JOINT, w + "_axle")] for w in WHEELS]
        )
        self.actuators = np.array([name(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, w) for w in WHEELS])
        self.gyro = int(self.model.sensor_adr[name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, "gyro")])
        # the chassis geom collides with plant geoms only, so its contact count is the collision test
        self.plant_contact = int(self.model.sensor_adr[name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, "plant_contact")])
        self.velocimeter = int(self.model.sensor_adr[name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, "velocimeter")])
        ticks = model_cfg.timestep * servo_cfg.rate
        if abs(1.0 / ticks - round(1.0 / ticks)) > 1e-9:
            raise ValueError(
                f"the servo rate {servo_cfg.rate} Hz must divide the MuJoCo rate {1 / model_cfg.timestep:g} Hz"
            )
        self.steps_per_tick = round(1.0 / ticks)
        self.rest_qpos = self._settle()

    def _settle(self) -> np.ndarray:
        """qpos of the robot at rest on flat ground (suspension sagged), from one simulated second."""
        mujoco = require_mujoco()
        data = mujoco.MjData(self.model)
        mujoco.mj_step(self.model, data, round(1.0 / self.model_cfg.timestep))
        return data.qpos.copy()

    def robot(self) -> MujocoRobot:
        return MujocoRobot(self)


class MujocoRobot:
    def __init__(self, template: RobotTemplate):
        mujoco = require_mujoco()
        self._mujoco = mujoco
        self.t = template
        self.model = copy.copy(template.model)
        self.data = mujoco.MjData(self.model)
        cfg = template.model_cfg
        self.servo = YawRateServo(template.servo_cfg, cfg.wheel_radius, cfg.track)
        self.path_length = 0.0
        self._park_all()

    # -- state ------------------------------------------------------------------------------

    def place(self, pose, speed: float) -> None:
        """Put the robot at world pose (x, y, yaw), level and sagged, already driving at `speed`
        straight ahead (croprl's robot starts at full speed with zero yaw rate)."""
        mujoco, d, t = self._mujoco, self.data, self.t
        x, y, yaw = (float(v) for v in pose)
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = t.rest_qpos
        d.qpos[0:2] = (x, y)
        d.qpos[3:7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        d.qvel[0:2] = (speed * math.cos(yaw), speed * math.sin(yaw))
        d.qvel[t.axles] = speed / t.model_cfg.wheel_radius
        d.ctrl[t.actuators] = speed / t.model_cfg.wheel_radius
        self.servo.reset()
        self.path_length = 0.0
        mujoco.mj_forward(self.model, d)

    @property
    def pose(self) -> tuple[float, float, float]:
        """World (x, y, yaw) of the footprint centre (the chassis frame)."""
        q = self.data.qpos
        w, qx, qy, qz = q[3], q[4], q[5], q[6]
        return float(q[0]), float(q[1]), math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))

    @property
    def yaw_rate(self) -> float:
        """The gyro's yaw rate (rad/s), chassis frame."""
        return float(self.data.sensordata[self.t.gyro + 2])

    @property
    def forward_speed(self) -> float:
        """The velocimeter's forward speed (m/s), chassis frame."""
        return float(self.data.sensordata[self.t.velocimeter])

    @property
    def body_velocity(self) -> tuple[float, float]:
        """(forward, leftward) velocity of the chassis frame origin in the chassis frame (m/s)."""
        _, _, yaw = self.pose
        vx, vy = self.data.qvel[0], self.data.qvel[1]
        c, s = math.cos(yaw), math.sin(yaw)
        return float(c * vx + s * vy), float(-s * vx + c * vy)

    # -- the plants near the robot ----------------------------------------------------------

    def _park_all(self):
        self.data.mocap_pos[:] = (0.0, 0.0, PARK_Z)

    def set_stalks(self, x: np.ndarray, y: np.ndarray, radius: np.ndarray, height: np.ndarray) -> None:
        """Stand the pool's stalks at these plants (at most the pool's size); the rest wait parked."""
        t, m, d = self.t, self.model, self.data
        k = len(x)
        if k > t.stalks:
            raise ValueError(f"{k} stalks near the robot but the pool holds {t.stalks}")
        g, mocap = t.stalk_geoms, t.stalk_mocap
        m.geom_size[g[:k], 0] = radius
        m.geom_size[g[:k], 1] = 0.5 * height
        # MuJoCo's collision culling reads these bounds: they must follow the size
        m.geom_aabb[g[:k], 3] = radius
        m.geom_aabb[g[:k], 4] = radius
        m.geom_aabb[g[:k], 5] = 0.5 * height
        m.geom_rbound[g[:k]] = np.hypot(radius, 0.5 * height)
        d.mocap_pos[mocap[:k], 0] = x
        d.mocap_pos[mocap[:k], 1] = y
        d.mocap_pos[mocap[:k], 2] = 0.5 * height
        d.mocap_pos[mocap[k:]] = (0.0, 0.0, PARK_Z)

    def set_leaves(self, centre: np.ndarray, half: np.ndarray, quat: np.ndarray) -> None:
        """Hang the pool's leaf boxes at these leaves (from `geometry.leaf_boxes`)."""
        t, m, d = self.t, self.model, self.data
        k = len(centre)
        if k > t.leaves:
            raise ValueError(f"{k} leaves near the robot but the pool holds {t.leaves}")
        g, mocap = t.leaf_geoms, t.leaf_mocap
        m.geom_size[g[:k]] = half
        m.geom_aabb[g[:k], 3:6] = half
        m.geom_rbound[g[:k]] = np.linalg.norm(half, axis=1)
        d.mocap_pos[mocap[:k]] = centre
        d.mocap_quat[mocap[:k]] = quat
        d.mocap_pos[mocap[k:]] = (0.0, 0.0, PARK_Z)

    # -- driving ----------------------------------------------------------------------------

    def drive(self, speed: float, omega_cmd: float, duration: float) -> bool:
        """Track (speed, omega_cmd) for `duration` s; True (and stopped where it touched) on the first
        contact between the chassis and a plant. Adds the distance driven in plan to `path_length`."""
        # this loop runs 13 M MuJoCo steps in a Table 3 sweep: local names, array views read once
        step, m, d, t = self._mujoco.mj_step, self.model, self.data, self.t
        sensors, qpos, ctrl = d.sensordata, d.qpos, d.ctrl
        gyro, velocimeter, contact = t.gyro + 2, t.velocimeter, t.plant_contact
        tick = t.steps_per_tick * t.model_cfg.timestep
        ticks = round(duration / tick)
        steps = range(t.steps_per_tick)
        wheel_speeds = self.servo.wheel_speeds
        x0, y0 = qpos[0], qpos[1]
        collided = False
        for _ in range(ticks):
            left, right = wheel_speeds(speed, omega_cmd, sensors[gyro], sensors[velocimeter], tick)
            ctrl[t.actuators] = (left, right, left, right)
            for _ in steps:
                step(m, d)
                if sensors[contact]:
                    collided = True
                    break
            x1, y1 = qpos[0], qpos[1]
            self.path_length += math.hypot(x1 - x0, y1 - y0)
            x0, y0 = x1, y1
            if collided:
                break
        return collided
