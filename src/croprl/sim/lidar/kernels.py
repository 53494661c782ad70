"""The CPU caster: one Numba kernel, parallel over environments, that scans each field in named steps.

The polar z-buffer: `depth` is a scan's buffer of horizontal hit distances (columns, channels), m, in
the level frame (the world turned by the sensor's yaw, at the sensor), and each stalk or leaf lowers
the entries its surface is nearer in (`splat_stalk`, `splat_leaf`). Only the columns a primitive's
angular extent can touch are tested, and each of those exactly, so the result equals testing every
column. For a level sensor all channels of a column share one horizontal ray: one 2-D intersection
per column serves them all, and a channel's height along its ray is t * tan_el.

A tilted sensor (`tilt_rays`) gives every ray of a column its own horizontal direction (ux, uy) and
slope: its splats (`splat_stalk_tilted`, `splat_leaf_tilted`) intersect each ray of a column, and
widen the columns a primitive can touch by the largest angle between a ray's horizontal direction
and its column's azimuth, which keeps them exact. Level environments of a batch take the level path
unchanged.

The columns a mount hides (`LidarConfig.sector_deg`) start with a hit limit of 0: no surface is
nearer, so they return nothing, and the full circle costs nothing for it.

A scan of one environment (`cast_one`): find the plants whose stalk or leaves can reach the cull box
and splat them (`splat_plants`, `splat_plant`), add the ground (`add_ground`, `add_ground_rays`), then
turn each (column, channel) of the columns they touched into a return with noise and dropout
(`ray_return`, `ray_point`) and write it as a point and/or into the row map's voxel bits
(`write_returns`), and finally the row map itself.

The row map's and the noise's scalar steps are plain Python where they are defined (`rowmap` imports
without Numba for the robot; `noise` is shared with the PyTorch path): they are compiled here. Numba's
on-disk cache is keyed by this file alone, which is why the splats live here too: after editing code
the kernel compiles in from another file (croprl.sim.field, croprl.sim.hashing, croprl.rowmap, `noise`),
delete the cache (`find src -name '*.nb[ic]' -delete`, or a fresh NUMBA_CACHE_DIR) or the old code runs.
"""

from __future__ import annotations

import math

import numpy as np

from croprl import rowmap
from croprl._jit import njit, prange, register_jitable
from croprl.sim import field as F
from croprl.sim.hashing import combine, uniform
from croprl.sim.lidar import noise
from croprl.sim.lidar.noise import DROPOUT_STREAM, NORMAL_TABLE

register_jitable(rowmap.cell_coordinates)  # called by accumulate_point
# once per return and once per plant and leaf: inlined, not called (a call per return, with its two
# arrays, cost 15 % of a row-map cast; the plant's and leaf's draws 5 % more)
accumulate_point = njit(rowmap.accumulate_point, inline="always")
occupancy_from_bits = njit(rowmap.occupancy_from_bits)
truncated_normal = njit(noise.truncated_normal, inline="always")
dropped = njit(noise.dropped, inline="always")
plant_at = njit(getattr(F.plant_at, "py_func", F.plant_at), inline="always")
leaf_at = njit(getattr(F.leaf_at, "py_func", F.leaf_at), inline="always")

# The steps of a scan, and the splats' helpers, are inlined by Numba (at its IR level): left as calls,
# with their many array arguments, they cost 5 % (row maps) to 13 % (full scans) of the kernel's time.
step = njit(inline="always")


# -- the primitives: one stalk or leaf into the depth buffer ------------------------------------


ANGLE_MARGIN = 2e-5  # rad, more than the error of fast_atan2 (1e-5): column ranges stay supersets


@njit
def fast_atan2(y, x):
    """atan2 to within 1e-5 rad (Abramowitz & Stegun 4.4.49), several times cheaper than libm's.

    Used only to pick which columns to test; each column's hit is then decided exactly, and the
    range is widened by ANGLE_MARGIN, so the result equals testing every column."""
    ax, ay = abs(x), abs(y)
    if ax == 0.0 and ay == 0.0:
        return 0.0
    swap = ay > ax
    z = ax / ay if swap else ay / ax
    z2 = z * z
    a = z * (0.9998660 + z2 * (-0.3302995 + z2 * (0.1801410 + z2 * (-0.0851330 + z2 * 0.0208351))))
    if swap:
        a = 0.5 * math.pi - a
    if x < 0.0:
        a = math.pi - a
    return -a if y < 0.0 else a


@step
def column_span(phi_lo, phi_hi, inv_dtheta, columns):
    """First and last column whose azimuth can lie in [phi_lo, phi_hi] (rad, less than a turn, from
    above -2 pi): m_lo..m_hi, shifted by a turn to start at 0 or more; those past `columns` wrap."""
    m_lo = math.ceil(phi_lo * inv_dtheta)
    m_hi = math.floor(phi_hi * inv_dtheta)
    if m_lo < 0:
        m_lo += columns
        m_hi += columns
    return m_lo, m_hi


@step
def shifted_column_span(phi_lo, phi_hi, shift, inv_dtheta, columns):
    """`column_span` of [phi_lo - shift, phi_hi + shift]: the columns that have a ray pointing into
    [phi_lo, phi_hi] when every ray points at most `shift` (rad) off its column's azimuth (0 for a
    level sensor). Every column when that is a turn or more."""
    if phi_hi - phi_lo + 2.0 * shift >= 2.0 * math.pi:
        return 0, columns - 1
    return column_span(phi_lo - shift, phi_hi + shift, inv_dtheta, columns)


@step
def stalk_span(px, py, radius, shift, inv_dtheta, columns):
    """(m_lo, m_hi, radius^2 - d^2): the columns a stalk (level-frame centre px, py) can touch, and
    the constant of its ray-circle intersection; an empty span when the sensor is inside it."""
    d2 = px * px + py * py
    if d2 <= radius * radius:
        return 0, -1, 0.0
    phi = fast_atan2(py, px)
    alpha = radius / math.sqrt(d2 - radius * radius) + ANGLE_MARGIN  # tan(half-width) >= half-width
    m_lo, m_hi = shifted_column_span(phi - alpha, phi + alpha, shift, inv_dtheta, columns)
    return m_lo, m_hi, radius * radius - d2


@step
def circle_crossing(px, py, r2_minus, ux, uy):
    """(t_in, t_out): where the horizontal ray (ux, uy) enters and leaves a stalk's circle (centre
    px, py; r2_minus = radius^2 - d^2, from `stalk_span`); t_in = inf when it misses it, or the circle
    lies behind."""
    b = px * ux + py * uy
    disc = r2_minus + b * b
    if disc < 0.0 or b <= 0.0:
        return np.inf, np.inf
    root = math.sqrt(disc)
    return b - root, b + root


@step
def stalk_ray(t_in, t_out, top, slope, current):
    """The nearer of `current` and a ray's hit on a stalk whose circle it enters at t_in and leaves at
    t_out: the side where the ray enters below the top, else the cap if it descends."""
    if t_in >= current:
        return current
    if t_in * slope <= top:  # the side; a hit below ground loses to the ground hit added later
        return t_in
    if slope < 0.0:  # above the top at entry, descending: the cap
        t_cap = top / slope
        if t_cap <= t_out and t_cap < current:
            return t_cap
    return current


@njit
def splat_stalk(depth, touched, px, py, radius, top, tan_el, cos_az, sin_az, inv_dtheta):
    """Nearest hits of one stalk (level-frame centre px, py; top z relative to the sensor)."""
    columns = cos_az.shape[0]
    m_lo, m_hi, r2_minus = stalk_span(px, py, radius, 0.0, inv_dtheta, columns)
    for m in range(m_lo, m_hi + 1):
        mm = m if m < columns else m - columns
        touched[mm] = 1
        t_in, t_out = circle_crossing(px, py, r2_minus, cos_az[mm], sin_az[mm])
        if t_in == np.inf:
            continue
        for k in range(tan_el.shape[0]):  # one horizontal ray serves the column's channels
            depth[mm, k] = stalk_ray(t_in, t_out, top, tan_el[k], depth[mm, k])


@njit
def splat_stalk_tilted(depth, touched, px, py, radius, top, beams, inv_dtheta):
    """`splat_stalk` for a tilted sensor: each ray of a column meets the circle on its own
    horizontal direction. beams = (ux, uy, slope, shift, ...) as `tilt_rays` gives them."""
    ux, uy, slope, shift = beams[0], beams[1], beams[2], beams[3]
    columns, channels = ux.shape
    m_lo, m_hi, r2_minus = stalk_span(px, py, radius, shift, inv_dtheta, columns)
    for m in range(m_lo, m_hi + 1):
        mm = m if m < columns else m - columns
        touched[mm] = 1
        for k in range(channels):  # no crossing: t_in = inf keeps the depth
            t_in, t_out = circle_crossing(px, py, r2_minus, ux[mm, k], uy[mm, k])
            depth[mm, k] = stalk_ray(t_in, t_out, top, slope[mm, k], depth[mm, k])


@step
def leaf_extent(ax, ay, bx, by, z_a, z_b, width):
    """(d_min, d_max, z_lo, z_hi): the nearest and the farthest horizontal distance of leaf a-b from
    the sensor, and the z span of its quad."""
    dx, dy = bx - ax, by - ay
    s_near = min(max(-(ax * dx + ay * dy) / (dx * dx + dy * dy + 1e-300), 0.0), 1.0)
    d_min = math.hypot(ax + s_near * dx, ay + s_near * dy)
    d_max = math.sqrt(max(ax * ax + ay * ay, bx * bx + by * by))
    return d_min, d_max, min(z_a, z_b), max(z_a, z_b) + width


@step
def band_reach(lo, hi, z_lo, z_hi, z_a, z_b, width, s_lo, s_hi):
    """Whether rays whose heights over a leaf's horizontal distances lie in [lo, hi] can meet its z
    span [z_lo, z_hi], and [s_lo, s_hi] grown by the part of its length a-b they can reach: the lower
    edge being z_a - s droop at s along a-b, where z_a - s droop <= hi and z_a - s droop + width >= lo."""
    if hi < z_lo or lo > z_hi:
        return False, s_lo, s_hi
    droop = z_a - z_b
    if droop > 0.0:
        s_lo = min(s_lo, (z_a - hi) / droop)
        s_hi = max(s_hi, (z_a + width - lo) / droop)
    return True, s_lo, s_hi


@step
def leaf_reach(ax, ay, bx, by, z_a, z_b, width, tan_el):
    """(k_lo, k_hi, s_lo, s_hi): the channels k_lo..k_hi - 1 that can hit a leaf (none when k_lo >=
    k_hi) and the part [s_lo, s_hi] of its length a-b they can reach (empty when s_lo > s_hi): an
    exact early-out, and a drooping leaf cast only in part (a leaf is thin: one or two channels reach
    most). Those channels are consecutive: tan_el ascends, and with it both ends of a channel's
    height band (a product with a distance >= 0 is monotone in floating point too), so a range, of
    any number of channels, is exactly the set."""
    # channel k can only hit where its height t * tan_el[k], over the leaf's horizontal distances
    # t in [d_min, d_max], meets the leaf's z span
    d_min, d_max, z_lo, z_hi = leaf_extent(ax, ay, bx, by, z_a, z_b, width)
    s_lo, s_hi = (1.0, 0.0) if z_a > z_b else (0.0, 1.0)  # drooping: grown to the part reached
    k_lo, k_hi = 0, 0
    for k in range(tan_el.shape[0]):
        lo_k, hi_k = min(d_min * tan_el[k], d_max * tan_el[k]), max(d_min * tan_el[k], d_max * tan_el[k])
        reached, s_lo, s_hi = band_reach(lo_k, hi_k, z_lo, z_hi, z_a, z_b, width, s_lo, s_hi)
        if reached:
            if k_hi == 0:
                k_lo = k
            k_hi = k + 1
    return k_lo, k_hi, max(s_lo, 0.0), min(s_hi, 1.0)


@step
def leaf_reach_tilted(ax, ay, bx, by, z_a, z_b, width, slope_lo, slope_hi):
    """`leaf_reach` for a tilted sensor, whose rays' slopes all lie in [slope_lo, slope_hi]: one band,
    so the channel range is (0, 1), every channel tested, or (0, 0), none."""
    d_min, d_max, z_lo, z_hi = leaf_extent(ax, ay, bx, by, z_a, z_b, width)
    s_lo, s_hi = (1.0, 0.0) if z_a > z_b else (0.0, 1.0)
    lo, hi = min(d_min * slope_lo, d_max * slope_lo), max(d_min * slope_hi, d_max * slope_hi)
    reached, s_lo, s_hi = band_reach(lo, hi, z_lo, z_hi, z_a, z_b, width, s_lo, s_hi)
    return 0, (1 if reached else 0), max(s_lo, 0.0), min(s_hi, 1.0)


@step
def segment_azimuths(ax, ay, dx, dy, s_lo, s_hi):
    """Azimuth interval (lo, hi), rad, of the part [s_lo, s_hi] of segment a + s d (seen from the
    sensor, the short way round), widened by ANGLE_MARGIN."""
    phi_a = fast_atan2(ay + s_lo * dy, ax + s_lo * dx)
    dphi = fast_atan2(ay + s_hi * dy, ax + s_hi * dx) - phi_a
    if dphi > math.pi:
        dphi -= 2.0 * math.pi
    elif dphi < -math.pi:
        dphi += 2.0 * math.pi
    return min(phi_a, phi_a + dphi) - ANGLE_MARGIN, max(phi_a, phi_a + dphi) + ANGLE_MARGIN


@step
def leaf_span(ax, ay, bx, by, reach, shift, inv_dtheta, columns):
    """(m_lo, m_hi): the columns a leaf can touch where rays reach it (reach = (k_lo, k_hi, s_lo, s_hi)
    as `leaf_reach` gives it), widened by `shift` as `shifted_column_span` says; empty when none do."""
    k_lo, k_hi, s_lo, s_hi = reach
    if k_lo >= k_hi or s_lo > s_hi:
        return 0, -1
    lo, hi = segment_azimuths(ax, ay, bx - ax, by - ay, s_lo, s_hi)
    return shifted_column_span(lo, hi, shift, inv_dtheta, columns)


@step
def leaf_crossing(ax, ay, dx, dy, cross_a, z_a, z_b, ux, uy):
    """Where the horizontal ray (ux, uy) crosses the leaf a + s d, s in [0, 1]: (t, the lower edge's
    z there), t = inf when it does not. cross_a = a x d."""
    denom = ux * dy - uy * dx
    if denom == 0.0:
        return np.inf, 0.0
    inv = 1.0 / denom
    t = cross_a * inv
    s = (ax * uy - ay * ux) * inv
    if t <= 0.0 or s < 0.0 or s > 1.0:
        return np.inf, 0.0
    return t, z_a + s * (z_b - z_a)


@njit
def splat_leaf(depth, touched, ax, ay, bx, by, z_a, z_b, width, tan_el, cos_az, sin_az, inv_dtheta):
    """Nearest hits of one leaf: the vertical quad over segment a-b whose lower edge runs from z_a
    to z_b and whose upper edge lies `width` above it (z relative to the sensor)."""
    columns = cos_az.shape[0]
    reach = leaf_reach(ax, ay, bx, by, z_a, z_b, width, tan_el)
    m_lo, m_hi = leaf_span(ax, ay, bx, by, reach, 0.0, inv_dtheta, columns)
    k_lo, k_hi = reach[0], reach[1]  # only the channels that can reach it are tested
    dx, dy = bx - ax, by - ay
    cross_a = ax * dy - ay * dx
    for m in range(m_lo, m_hi + 1):
        mm = m if m < columns else m - columns
        touched[mm] = 1
        t, z_low = leaf_crossing(ax, ay, dx, dy, cross_a, z_a, z_b, cos_az[mm], sin_az[mm])
        if t == np.inf:
            continue
        z_high = z_low + width
        for k in range(k_lo, k_hi):  # branch-free: these outcomes are unpredictable
            z = t * tan_el[k]
            current = depth[mm, k]
            ok = (z >= z_low) & (z <= z_high) & (t < current)
            depth[mm, k] = t if ok else current


@njit
def splat_leaf_tilted(depth, touched, ax, ay, bx, by, z_a, z_b, width, beams, inv_dtheta):
    """`splat_leaf` for a tilted sensor: each ray of a column crosses the leaf on its own horizontal
    direction. beams = (ux, uy, slope, shift, lowest slope, highest slope) as `tilt_rays` gives them."""
    ux, uy, slope, shift = beams[0], beams[1], beams[2], beams[3]
    columns, channels = ux.shape
    reach = leaf_reach_tilted(ax, ay, bx, by, z_a, z_b, width, beams[4], beams[5])
    m_lo, m_hi = leaf_span(ax, ay, bx, by, reach, shift, inv_dtheta, columns)
    dx, dy = bx - ax, by - ay
    cross_a = ax * dy - ay * dx
    for m in range(m_lo, m_hi + 1):
        mm = m if m < columns else m - columns
        touched[mm] = 1
        for k in range(channels):  # branch-free, as in splat_leaf; no crossing: t = inf is no hit
            t, z_low = leaf_crossing(ax, ay, dx, dy, cross_a, z_a, z_b, ux[mm, k], uy[mm, k])
            z = t * slope[mm, k]
            current = depth[mm, k]
            ok = (z >= z_low) & (z <= z_low + width) & (t < current)
            depth[mm, k] = t if ok else current


# -- a tilted sensor's rays ----------------------------------------------------------------------


@step
def tilted_ray(tilt, x0, y0, z0):
    """Level-frame (ux, uy, slope, h) of the unit ray d0 = (x0, y0, z0) of a sensor tilted by `tilt`:
    d = tilt @ d0, h = |d_xy| its horizontal part, (ux, uy) = d_xy / h its horizontal direction,
    slope = d_z / h the height it gains per metre of horizontal distance. (The PyTorch path computes
    these in the same order, so both casters cast the same rays to the last bit.)"""
    dx = tilt[0, 0] * x0 + tilt[0, 1] * y0 + tilt[0, 2] * z0
    dy = tilt[1, 0] * x0 + tilt[1, 1] * y0 + tilt[1, 2] * z0
    dz = tilt[2, 0] * x0 + tilt[2, 1] * y0 + tilt[2, 2] * z0
    h = math.sqrt(dx * dx + dy * dy)
    return dx / h, dy / h, dz / h, h


@step
def box_exit(ux, uy, box):
    """Horizontal distance at which the ray (ux, uy) from the sensor leaves `box` (as `hit_limits`)."""
    tx = box[1] / ux if ux > 0.0 else (box[0] / ux if ux < 0.0 else np.inf)
    ty = box[3] / uy if uy > 0.0 else (box[2] / uy if uy < 0.0 else np.inf)
    return min(tx, ty)


@step
def tilt_rays(tilt, rays, box, max_range):
    """The rays of a sensor tilted by `tilt` (3, 3), each (columns, channels): (ux, uy, slope, h) as
    `tilted_ray` gives them and its hit limit (the exit of (ux, uy) from the box, or max range); and
    beams = (ux, uy, slope, shift, the lowest slope, the highest slope), shift the largest angle
    between a ray's horizontal direction and its column's azimuth (rad, widened by ANGLE_MARGIN).
    The columns the mount hides get a hit limit of 0, as `culling.hit_limits` gives a level sensor's."""
    _, cos_el, sin_el, cos_az, sin_az, hidden = rays
    columns, channels = cos_az.shape[0], cos_el.shape[0]
    per_ray = np.empty((5, columns, channels))
    ux, uy, slope, horizontal, limit = per_ray[0], per_ray[1], per_ray[2], per_ray[3], per_ray[4]
    nearest, slope_lo, slope_hi = 1.0, np.inf, -np.inf  # nearest: the least cos(ray to its column)
    for m in range(columns):
        for k in range(channels):
            x, y, z, h = tilted_ray(tilt, cos_el[k] * cos_az[m], cos_el[k] * sin_az[m], sin_el[k])
            ux[m, k], uy[m, k], slope[m, k], horizontal[m, k] = x, y, z, h
            limit[m, k] = min(box_exit(x, y, box), max_range * h)
            nearest = min(nearest, x * cos_az[m] + y * sin_az[m])
            slope_lo, slope_hi = min(slope_lo, z), max(slope_hi, z)
    for m in hidden:  # none for the full circle
        limit[m, :] = 0.0
    # one acos, not an atan2 per ray (40 us a scan less): a cosine off by 1e-15 moves it < 1e-7 rad
    shift = math.acos(max(nearest, -1.0)) + ANGLE_MARGIN
    return (ux, uy, slope, shift, slope_lo, slope_hi), horizontal, limit


# -- a scan ----------------------------------------------------------------------------------


@step
def world_box(box, sx, sy, c, s):
    """World-frame bounding box (x_lo, x_hi, y_lo, y_hi) of the level-frame box of a sensor at
    (sx, sy) turned by the yaw whose cosine and sine are c, s."""
    wx_lo, wx_hi, wy_lo, wy_hi = np.inf, -np.inf, np.inf, -np.inf
    for bx in (box[0], box[1]):
        for by in (box[2], box[3]):
            wx = sx + c * bx - s * by
            wy = sy + s * bx + c * by
            wx_lo, wx_hi = min(wx_lo, wx), max(wx_hi, wx)
            wy_lo, wy_hi = min(wy_lo, wy), max(wy_hi, wy)
    return wx_lo, wx_hi, wy_lo, wy_hi


@step
def splat_plants(depth, touched, p, fkey, sensor, box, mount_z, rays, inv_dtheta, tilted, beams):
    """Splat every plant of field `p` whose reach overlaps the box's world bounds: rows by their
    lateral band, plants by their index range along x. sensor = (x, y, yaw, cos yaw, sin yaw); a
    `tilted` sensor's rays are `beams` (`tilt_rays`), a level one's `rays`."""
    sx, sy, _, c, s = sensor
    # unpacked once per scan: reading the arrays out of the `rays` tuple per plant, even in an
    # inlined step, made full scans 5 % slower
    tan_el, cos_az, sin_az = rays.tan_el, rays.cos_az, rays.sin_az
    slopes = (beams[4], beams[5])  # the lowest and the highest ray's slope
    wx_lo, wx_hi, wy_lo, wy_hi = world_box(box, sx, sy, c, s)
    leaves = int(p[F.LEAVES])
    reach = p[F.RADIUS_MAX] + (p[F.LEAF_REACH_MAX] if leaves > 0 else 0.0)
    extent = p[F.JITTER] + reach
    spacing = p[F.PLANT_SPACING]
    i_lo = max(math.floor((wx_lo - extent) / spacing), 0)
    i_hi = min(math.ceil((wx_hi + extent) / spacing), math.floor(p[F.ROW_LENGTH] / spacing) + 1)
    n = int(p[F.ROWS_PER_SIDE])
    for row in range(-n, n):
        y_row = (row + 0.5) * p[F.ROW_SPACING]
        if y_row + p[F.AMPLITUDE] + extent < wy_lo or y_row - p[F.AMPLITUDE] - extent > wy_hi:
            continue
        for i in range(i_lo, i_hi + 1):
            splat_plant(depth, touched, p, fkey, row, i, leaves, reach, sensor, box, mount_z, tan_el, cos_az,
                        sin_az, inv_dtheta, slopes, tilted, beams)  # fmt: skip


@step
def splat_plant(depth, touched, p, fkey, row, i, leaves, reach, sensor, box, mount_z, tan_el, cos_az, sin_az,
                inv_dtheta, slopes, tilted, beams):  # fmt: skip
    """Splat plant i of `row`, its stalk and its leaves, where they reach into the box.

    A hit is nearer than the ray's exit from the box, so inside the box: a stalk (or leaf) that does
    not reach into the box cannot be hit, and skipping it is exact."""
    present, x, y, radius, height = plant_at(p, fkey, row, i)
    if not present:
        return
    sx, sy, yaw, c, s = sensor
    px = c * (x - sx) + s * (y - sy)
    py = -s * (x - sx) + c * (y - sy)
    if px + reach < box[0] or px - reach > box[1] or py + reach < box[2] or py - reach > box[3]:
        return
    if not (px + radius < box[0] or px - radius > box[1] or py + radius < box[2] or py - radius > box[3]):
        if tilted:
            splat_stalk_tilted(depth, touched, px, py, radius, height - mount_z, beams, inv_dtheta)
        else:
            splat_stalk(depth, touched, px, py, radius, height - mount_z, tan_el, cos_az, sin_az, inv_dtheta)
    # the rays' height band at the farthest any leaf of this plant can be
    far = math.sqrt(px * px + py * py) + reach
    band_lo, band_hi = far * min(slopes[0], 0.0), far * max(slopes[1], 0.0)
    for leaf in range(leaves):
        azimuth, base, length, droop, width = leaf_at(p, fkey, row, i, leaf, radius, height)
        if base - droop - mount_z > band_hi or base + width - mount_z < band_lo:
            continue
        ca, sa = math.cos(azimuth - yaw), math.sin(azimuth - yaw)
        ax, ay = px + radius * ca, py + radius * sa
        bx, by = ax + length * ca, ay + length * sa
        if max(ax, bx) < box[0] or min(ax, bx) > box[1] or max(ay, by) < box[2] or min(ay, by) > box[3]:
            continue
        z_a, z_b = base - mount_z, base - droop - mount_z
        if tilted:
            splat_leaf_tilted(depth, touched, ax, ay, bx, by, z_a, z_b, width, beams, inv_dtheta)
        else:
            splat_leaf(depth, touched, ax, ay, bx, by, z_a, z_b, width, tan_el, cos_az, sin_az, inv_dtheta)


@step
def add_ground(depth, touched, tan_el, limit_max, mount_z):
    """The ground plane: each descending channel meets it at one horizontal distance."""
    for k in range(tan_el.shape[0]):
        t_ground = mount_z / -tan_el[k] if tan_el[k] < 0.0 else np.inf
        if t_ground < limit_max[k]:  # else no column of this ring can return the ground
            touched[:] = 1
            for m in range(depth.shape[0]):
                depth[m, k] = min(depth[m, k], t_ground)


@step
def add_ground_rays(depth, slope, mount_z):
    """The ground plane z = 0 under a tilted sensor mount_z above it: each descending ray meets it
    at its own horizontal distance."""
    for m in range(depth.shape[0]):
        for k in range(depth.shape[1]):
            if slope[m, k] < 0.0:
                depth[m, k] = min(depth[m, k], mount_z / -slope[m, k])


@step
def ray_return(t, t_limit, noise_key, ray, horizontal, min_range, noise_std, dropout):
    """(returned, range in m) of a ray whose nearest hit lies t (horizontal) away: no return past
    t_limit, nor when dropped, nor nearer than the minimum range after noise. `horizontal` is the
    horizontal part of the ray's unit direction (cos_el for a level sensor)."""
    if not t < t_limit:
        return False, 0.0
    key = combine(noise_key, ray)
    if dropout > 0.0 and dropped(uniform(key, DROPOUT_STREAM), dropout):
        return False, 0.0
    rng = t / horizontal
    if noise_std > 0.0:
        rng += noise_std * truncated_normal(key, NORMAL_TABLE)
    return rng >= min_range and rng > 0.0, rng


@step
def ray_point(hit, rng, cos_el, sin_el, cos_az, sin_az):
    """Sensor-frame float32 point (x, y, z) of a return at range rng, m, along a ray (in the sensor
    frame, tilted or not); NaN for none."""
    if not hit:
        return np.float32(np.nan), np.float32(np.nan), np.float32(np.nan)
    return np.float32(rng * cos_el * cos_az), np.float32(rng * cos_el * sin_az), np.float32(rng * sin_el)


@step
def write_returns(e, depth, touched, limit, horizontal, noise_key, rays, lidar_scalars, points_out, bits, map_spec):
    """Every ray's return as a sensor-frame float32 point (NaN for none): into points_out[e] and/or
    the row map's voxel bits, as map_spec = (row-map float32 constants (N, 5), one row per scan,
    levels, want points, want row map, cells_x, cells_y) asks. Columns not `touched` (no splat and
    no ground lowered their depth) hold no return: a row-map cast passes them by.

    The returns are gathered first and put into the voxel bits after, in a loop of their own: one
    loop per ray that also waited on the bits' read-modify-write made a row-map cast 10 % slower."""
    map_constants, map_levels, want_points, want_map, cells_x, cells_y = map_spec
    _, cos_el, sin_el, cos_az, sin_az, _ = rays  # once per scan, as in splat_plants
    min_range, noise_std, dropout = lidar_scalars[2], lidar_scalars[3], lidar_scalars[4]
    constants = map_constants[e]  # this scan's: a row map in units of the row spacing reads its field's
    channels = cos_el.shape[0]
    returns = np.empty((depth.shape[0] * channels if want_map else 1, 3), dtype=np.float32)
    count = 0
    for m in range(depth.shape[0]):
        if not (want_points or touched[m]):
            continue
        for k in range(channels):
            ray = m * channels + k
            hit, rng = ray_return(
                depth[m, k], limit[m, k], noise_key, ray, horizontal[m, k], min_range, noise_std, dropout
            )
            if not (hit or want_points):
                continue
            x, y, z = ray_point(hit, rng, cos_el[k], sin_el[k], cos_az[m], sin_az[m])
            if hit and want_map:
                returns[count, 0], returns[count, 1], returns[count, 2] = x, y, z
                count += 1
            if want_points:
                points_out[e, ray, 0] = x
                points_out[e, ray, 1] = y
                points_out[e, ray, 2] = z
    for r in range(count):
        accumulate_point(bits, returns[r, 0], returns[r, 1], returns[r, 2], constants, cells_x, cells_y, map_levels)


@step
def cast_one(e, params, seeds, poses, box, level, rays, tilts, lidar_scalars, noise_keys, outputs, map_spec):
    """Scan of environment e. level = a level sensor's (hit limit per column and channel, its max
    per channel, cos_el per column and channel); tilts = (each environment's tilt (N, 3, 3), whether
    it is tilted (N,)); outputs = (points, row maps); lidar_scalars = this environment's (mount
    height, max range, min range, noise std, dropout probability); map_spec as `write_returns`
    takes it."""
    limit, limit_max, horizontal = level
    points_out, map_out = outputs
    mount_z = lidar_scalars[0]
    tilted = tilts[1][e]
    # a level scan's: only its lowest and highest slope are read
    beams = (horizontal, horizontal, horizontal, 0.0, rays.tan_el[0], rays.tan_el[-1])
    if tilted:
        beams, horizontal, limit = tilt_rays(tilts[0][e], rays, box, lidar_scalars[1])
    depth = limit.copy()
    inv_dtheta = rays.cos_az.shape[0] / (2.0 * math.pi)
    yaw = poses[e, 2]
    sensor = (poses[e, 0], poses[e, 1], yaw, math.cos(yaw), math.sin(yaw))
    # the columns a splat or the ground may have lowered: the others hold no hit, and writing the
    # returns skips them (a row-map cast's splats touch a few hundred of the 1800: 5 % of its time)
    touched = np.zeros(depth.shape[0], dtype=np.uint8)
    fkey = F.field_key(seeds[e])
    splat_plants(depth, touched, params[e], fkey, sensor, box, mount_z, rays, inv_dtheta, tilted, beams)
    if tilted:
        add_ground_rays(depth, beams[2], mount_z)
        touched[:] = 1
    else:
        add_ground(depth, touched, rays.tan_el, limit_max, mount_z)
    want_map = map_spec[3]
    bits = np.zeros(map_out.shape[1] * map_out.shape[2] if want_map else 1, dtype=np.int64)
    write_returns(
        e, depth, touched, limit, horizontal, noise_keys[e], rays, lidar_scalars, points_out, bits, map_spec
    )
    if want_map:
        occupancy_from_bits(bits, map_spec[1], map_out[e])


@njit(parallel=True)
def cast_kernel(params, seeds, poses, box, level, rays, tilts, lidar_scalars, noise_keys, outputs, map_spec):
    for e in prange(params.shape[0]):
        cast_one(e, params, seeds, poses, box, level, rays, tilts, lidar_scalars[e], noise_keys, outputs, map_spec)
