"""The top view that follows one robot: its field's stalks, the corridor's centre line, the robot's
footprint and the LiDAR's hits of its newest scan.

It is drawn in coordinates relative to the robot (world-aligned, shifted by the robot's position)
with fixed limits, so a frame redraws only what moves. `croprl play` draws it beside the row map and
the yaw-rate command (`croprl.evaluate.play`); the Gymnasium adapter renders it alone, one RGB frame
per environment (`croprl.sim.gym_env`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from croprl.sim import field as F
from croprl.sim.lidar import sensor_poses
from croprl.world.lidar import LidarConfig

VIEW_BEHIND, VIEW_AHEAD, VIEW_SIDE = 1.5, 3.5, 2.0  # m, the window around the robot
FRAME_SIZE = (4.5, 3.6)  # in, at FRAME_DPI: 360 x 288 pixels, even for a video codec's sake
FRAME_DPI = 80


def world_hits(pose: torch.Tensor, points: np.ndarray, lidar: LidarConfig) -> np.ndarray:
    """(M, 2) world x, y of a scan's returns: `points` (P, 3) in the sensor frame (NaN: no return),
    taken from the robot pose (3,) (x, y, yaw)."""
    sx, sy, yaw = (float(v) for v in sensor_poses(pose.reshape(1, 3), lidar)[0])
    c, s = math.cos(yaw), math.sin(yaw)
    hit = np.isfinite(points[:, 0])
    px, py = points[hit, 0], points[hit, 1]
    return np.stack((sx + c * px - s * py, sy + s * px + c * py), axis=1)


def plants_near(params: torch.Tensor, seeds: torch.Tensor, x_lo: float, x_hi: float) -> np.ndarray:
    """(K, 2) world x, y of the stalks of one environment's field (params (1, K), seeds (1,)) in [x_lo, x_hi]."""
    plants = F.plants_in_box(params, seeds, x_lo, x_hi)
    return np.stack((plants["x"].numpy(), plants["y"].numpy()), axis=1)


def footprint(pose, length: float, width: float) -> np.ndarray:
    """(4, 2) corners of a robot of `length` x `width` (m) at pose (x, y, yaw)."""
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    return np.stack((x + c * corners[:, 0] - s * corners[:, 1], y + s * corners[:, 0] + c * corners[:, 1]), axis=1)


class TopView:
    """The top view's artists on matplotlib axes `ax`; `show` moves them to one control step.

    `animated`: the artists are left out of the figure's own draw, for a caller that blits them
    (`artists`) over a background it saved once."""

    def __init__(self, ax, robot_length: float, robot_width: float, animated: bool = False):
        from matplotlib.patches import Polygon

        self.robot_length, self.robot_width = robot_length, robot_width
        self.stalks = ax.scatter([], [], s=14, color="tab:green", label="stalks", animated=animated)
        (self.centre,) = ax.plot([], [], color="0.6", lw=0.8, ls="--", label="corridor centre", animated=animated)
        self.hits = ax.scatter([], [], s=1.5, color="tab:red", label="LiDAR hits", animated=animated)
        self.body = Polygon(np.zeros((4, 2)), color="tab:blue", alpha=0.7, label="robot", animated=animated)
        ax.add_patch(self.body)
        ax.set(
            xlim=(-VIEW_BEHIND, VIEW_AHEAD),
            ylim=(-VIEW_SIDE, VIEW_SIDE),
            aspect="equal",
            xlabel="x - x_robot, along the row (m)",
            ylabel="y - y_robot, left (m)",
        )
        self.legend = ax.legend(fontsize=6, loc="upper left")
        self.legend.set_animated(animated)  # drawn over the moving artists, not under them

    @property
    def artists(self) -> tuple:
        """What moves, in drawing order (the legend last)."""
        return (self.centre, self.stalks, self.hits, self.body, self.legend)

    def show(self, pose, plant_xy: np.ndarray, hits: np.ndarray, amplitude: float, frequency: float) -> None:
        """The robot at pose (x, y, yaw); `plant_xy` (K, 2) and `hits` (M, 2) in world x, y; the
        corridor's centre line c(x) = A sin(f x)."""
        x, y, yaw = (float(v) for v in pose)
        near = np.abs(plant_xy[:, 0] - x) < VIEW_AHEAD + 0.5
        self.stalks.set_offsets(plant_xy[near] - (x, y))
        cx = np.linspace(x - VIEW_BEHIND, x + VIEW_AHEAD, 120)
        self.centre.set_data(cx - x, F.sinusoid_centre(amplitude, frequency, cx) - y)
        self.hits.set_offsets(hits - (x, y) if len(hits) else np.empty((0, 2)))
        self.body.set_xy(footprint((0.0, 0.0, yaw), self.robot_length, self.robot_width))


class TopViewFrames:
    """RGB frames (H, W, 3) uint8 of the top view alone: one figure, drawn once, its moving artists
    blitted per frame. Without pyplot (no global figure state)."""

    def __init__(self, robot_length: float, robot_width: float, lidar: LidarConfig):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.lidar = lidar
        self.figure = Figure(figsize=FRAME_SIZE, dpi=FRAME_DPI)
        self.canvas = FigureCanvasAgg(self.figure)
        self.ax = self.figure.add_subplot()
        self.view = TopView(self.ax, robot_length, robot_width, animated=True)
        self.heading = self.ax.set_title(" ", fontsize=8, animated=True)
        self.figure.tight_layout()
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.figure.bbox)

    def frame(self, pose, params, seeds, points, label: str) -> np.ndarray:
        """One robot at pose (3,) in the field of params (1, K) and seeds (1,), with the returns
        `points` (P, 3) of its newest scan in the sensor frame (NaN: none), titled `label`."""
        x = float(pose[0])
        plants = plants_near(params, seeds, x - VIEW_BEHIND - 0.5, x + VIEW_AHEAD + 0.5)
        hits = world_hits(pose, np.asarray(points), self.lidar)
        self.view.show(pose, plants, hits, float(params[0, F.AMPLITUDE]), float(params[0, F.FREQUENCY]))
        self.heading.set_text(f"{label}: x = {x:.2f} m, y = {float(pose[1]):+.2f} m")
        self.canvas.restore_region(self.background)
        for artist in (*self.view.artists, self.heading):
            self.ax.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
