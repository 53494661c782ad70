"""The spinning LiDAR (a Velodyne VLP-16, 16 channels x 1800 columns per revolution, or another of
croprl.world.sensors), cast against the field.

Laid out as Isaac Lab lays out its ray caster:

    config      LidarConfig: channels, columns, range, noise, mount (units in comments)
    pattern     the rays: elevations, azimuths, each point's ring, directions; the point order; tilts;
                the columns the mount's sector leaves (`visible_columns`)
    noise       range noise and dropout, one definition for both casters
    culling     the cull box of a row-map cast (grown for a tilted sensor) and each ray's hit limit (exact)
    kernels     the CPU caster (Numba): stalks and leaves splatted into a polar z-buffer, one scan per
                environment in named steps, parallel over environments
    torch_cast  the dense batched caster (PyTorch: CUDA, and the kernel's reference)
    sensor      Lidar, the batched sensor: `update` scans every environment

The caster is analytic ("polar z-buffer"): every stalk (cylinder with a top cap) and leaf (vertical
planar quad) is splatted into the azimuth columns it covers, and each column's channels keep their
nearest hit. For a level sensor all channels of a column share one horizontal ray, so one 2-D
intersection serves them all. A tilted sensor (rolled and pitched: a mount error, uneven ground) gives
each ray its own horizontal direction and slope, and both casters intersect every ray of a column;
the ground stays the world plane z = 0, the sensor mount_height above it, and points stay in the
sensor frame, as a tilted real sensor reports them.
"""


from croprl.sim.lidar.culling import cull_box
from croprl.sim.lidar.noise import NOISE_CLIP
from croprl.sim.lidar.pattern import (
    RayPattern,
    azimuths,
    channel_of_points,
    elevations,
    ray_directions,
    ray_pattern,
    ring_of_points,
    rotation_angles,
    tilt_matrices,
)
from croprl.sim.lidar.sensor import Lidar, sensor_poses

__all__ = [
    "NOISE_CLIP",
    "Lidar",
    "RayPattern",
    "azimuths",
    "channel_of_points",
    "cull_box",
    "elevations",
    "ray_directions",
    "ray_pattern",
    "ring_of_points",
    "rotation_angles",
    "sensor_poses",
    "tilt_matrices",
]
