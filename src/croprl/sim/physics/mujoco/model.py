"""The MuJoCo model of a TerraSentia-class robot: a 15 kg skid-steer multibody on four driven wheels.

Frames as everywhere in croprl: world x along the rows, z up, ground at z = 0; the chassis body's
frame is the footprint centre on the ground, x forward. The model has:

- a chassis (13 kg box geom whose plan view is the 0.54 m x 0.32 m footprint, so that MuJoCo's
  contacts between it and a stalk are croprl's footprint-versus-stalk collision; it spans z 0.12 to
  0.35 m, under every stalk top and above the wheel hubs);
- four wheel bodies, each on a vertical spring-damper (slide joint) and a driven hinge with a rotor
  armature; the ground contact is a sphere with an elliptic (isotropic) friction cone;
- a velocity servo (actuator) per wheel, torque-limited like a hub motor;
- a gyro and a velocimeter on the chassis (what the embedded controller closes its loops around),
  and a contact sensor counting the chassis's contacts (the chassis collides with plants only);
- a pool of mocap stalks (cylinders) and, when leaves collide, mocap leaves (thin boxes) that
  `croprl.sim.physics.mujoco.pool` moves to the plants near the robot: only the geometry near the robot is live.

The rotor armature, the per-wheel springs and the sphere wheels are what SPEC.md's measured prototype
needed to behave physically (a statically indeterminate four-wheel base needs compliance to share its
load; a sphere skids without catching on a rim edge). The cone must be elliptic: MuJoCo's
pyramidal cone (4 edges along the world's x and y axes) makes friction depend on the heading, and a
turning robot's yaw rate then swings by +-30 % with every quarter turn, open or closed loop. Mocap bodies,
not world geoms moved by editing `geom_pos`: MuJoCo precomputes bounding volumes of static geoms and
silently misses collisions with geoms moved behind its back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# contype / conaffinity bits: wheels touch the ground, the chassis touches plants, nothing else collides
_GROUND, _WHEEL, _PLANT = 1, 2, 4

PARK_Z = -50.0  # m, where unused pool geoms wait (far below the ground: nothing reaches them)


@dataclass(frozen=True)
class RobotModelConfig:
    """Masses, geometry and contact parameters of the MuJoCo robot."""

    length: float = 0.54  # m, footprint along x (croprl's RobotConfig.length)
    width: float = 0.32  # m, footprint along y
    body_bottom: float = 0.12  # m, lower face of the chassis box above the ground
    body_height: float = 0.35  # m, upper face (croprl's RobotConfig.body_height)
    chassis_mass: float = 13.0  # kg; with four 0.5 kg wheels the platform weighs 15 kg
    wheel_mass: float = 0.5  # kg
    wheel_radius: float = 0.09  # m
    wheelbase: float = 0.30  # m, front to rear axle
    track: float = 0.27  # m, left to right wheel centres
    friction: float = 0.9  # sliding friction coefficient, wheel on soil
    armature: float = 0.05  # kg m^2, rotor inertia reflected to each wheel joint
    suspension_stiffness: float = 3000.0  # N/m per wheel (about 1.2 cm sag under 15 kg)
    suspension_damping: float = 150.0  # N s/m per wheel (about 0.7 of critical)
    servo_gain: float = 20.0  # N m s/rad, wheel velocity servo: torque = gain * (w_set - w)
    motor_torque: float = 8.0  # N m, hub motor limit per wheel
    timestep: float = 0.002  # s, MuJoCo step (500 Hz)

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"RobotModelConfig.{name} must be a finite number > 0, got {value!r}")
        if self.body_bottom >= self.body_height:
            raise ValueError(
                f"RobotModelConfig.body_bottom {self.body_bottom} must lie below body_height {self.body_height}"
            )
        if self.track >= self.width or self.wheelbase >= self.length:
            raise ValueError(
                "RobotModelConfig: the wheels must stand inside the footprint (track < width, wheelbase < length)"
            )

    @property
    def mass(self) -> float:
        return self.chassis_mass + 4 * self.wheel_mass


def _wheel(name: str, x: float, y: float, cfg: RobotModelConfig) -> str:
    r = cfg.wheel_radius
    # the spring's rest position sits above its static sag, so the loaded wheel rests near z = r
    sag = cfg.mass * 9.81 / 4 / cfg.suspension_stiffness
    return f"""
      <body name="{name}" pos="{x} {y} {r}">
        <joint name="{name}_spring" type="slide" axis="0 0 1" stiffness="{cfg.suspension_stiffness}"
               springref="{-sag}" damping="{cfg.suspension_damping}" range="-0.04 0.04" limited="true"/>
        <joint name="{name}_axle" type="hinge" axis="0 1 0" armature="{cfg.armature}" damping="0.01"/>
        <geom name="{name}_tyre" type="sphere" size="{r}" mass="{cfg.wheel_mass}" contype="{_WHEEL}"
              conaffinity="{_GROUND}" condim="3" friction="{cfg.friction} 0.005 0.0001"/>
      </body>"""


def world_xml(cfg: RobotModelConfig, stalks: int, leaves: int, ground_size: float = 200.0) -> str:
    """MJCF of ground, robot and a pool of `stalks` mocap cylinders and `leaves` mocap boxes."""
    if stalks < 0 or leaves < 0:
        raise ValueError(f"pool sizes must be >= 0, got stalks={stalks}, leaves={leaves}")
    hx, hy = cfg.length / 2, cfg.width / 2
    hz = (cfg.body_height - cfg.body_bottom) / 2
    zc = (cfg.body_height + cfg.body_bottom) / 2
    ax, ay = cfg.wheelbase / 2, cfg.track / 2
    wheels = "".join(
        _wheel(name, x, y, cfg)
        for name, x, y in (
            ("front_left", ax, ay),
            ("front_right", ax, -ay),
            ("rear_left", -ax, ay),
            ("rear_right", -ax, -ay),
        )
    )
    actuators = "".join(
        f'<velocity name="{name}" joint="{name}_axle" kv="{cfg.servo_gain}" forcerange="{-cfg.motor_torque} '
        f'{cfg.motor_torque}" forcelimited="true" ctrlrange="-100 100"/>'
        for name in ("front_left", "front_right", "rear_left", "rear_right")
    )
    pool = "".join(
        f'<body name="stalk{i}" mocap="true" pos="0 0 {PARK_Z}"><geom name="stalk{i}" type="cylinder" size="0.02 1"'
        f' contype="{_PLANT}" conaffinity="0"/></body>'
        for i in range(stalks)
    )
    pool += "".join(
        f'<body name="leaf{i}" mocap="true" pos="0 0 {PARK_Z}"><geom name="leaf{i}" type="box" size="0.1 0.0005 0.02"'
        f' contype="{_PLANT}" conaffinity="0"/></body>'
        for i in range(leaves)
    )
    return f"""<mujoco model="croprl_terrasentia">
  <option timestep="{cfg.timestep}" integrator="implicitfast" cone="elliptic"/>
  <worldbody>
    <geom name="ground" type="plane" size="{ground_size} {ground_size} 0.1" contype="{_GROUND}"
          conaffinity="{_WHEEL}" friction="{cfg.friction} 0.005 0.0001"/>
    <body name="chassis" pos="0 0 0">
      <freejoint name="chassis"/>
      <geom name="chassis" type="box" size="{hx} {hy} {hz}" pos="0 0 {zc}" mass="{cfg.chassis_mass}"
            contype="0" conaffinity="{_PLANT}"/>
      <site name="imu" pos="0 0 {zc}"/>{wheels}
    </body>
    {pool}
  </worldbody>
  <actuator>{actuators}</actuator>
  <sensor><gyro name="gyro" site="imu"/><velocimeter name="velocimeter" site="imu"/>
    <contact name="plant_contact" geom1="chassis" num="1" data="found"/></sensor>
</mujoco>"""
