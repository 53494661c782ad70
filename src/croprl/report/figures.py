"""The paper's figures, measured in croprl: navigation trajectories, Table 3 as box plots, downsampling.

Every figure is a small matplotlib (Agg) PNG whose title names the world it was measured in (the
`default` and `clean` worlds differ enough that a figure without its world is not a result).

- `trajectory_figure`: the paper's "navigation trajectories" (ten trials of a 10 m row, straight and
  curved, per policy), drawn as lateral deviation from the corridor centre against distance along
  the row, between the two plant rows that bound the corridor.
- `distance_boxplots`: the Table 3 sweep, distance before collision per trial against row frequency
  and amplitude, with the paper's IsaacSim means beside ours.
- `downsampling_figure`: the paper's downsampling figure, scans along a curved row (top) and the
  30 x 30 row maps the policy reads (bottom).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from croprl.controllers import Controller
from croprl.deploy.atomic import atomic_write
from croprl.evaluate.protocol import evaluate_fields
from croprl.evaluate.sweep import PAPER_TABLE3
from croprl.sim import field as F
from croprl.world import WorldConfig
from croprl.world.field import FieldConfig

DPI = 110

# SPEC.md's Table 3 (IsaacSim, 100 m rows, 15 trials), kept in one place: croprl.evaluate.sweep


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    try:
        with atomic_write(path) as handle:  # a report's figure is whole or absent, as its tables
            fig.savefig(handle, format=path.suffix[1:].lower() or "png", dpi=DPI)
    finally:
        _pyplot().close(fig)
    return path


def _number(value) -> float:
    """A field parameter as one number (the middle of a (min, max) range)."""
    return float(sum(value) / 2) if isinstance(value, tuple | list) else float(value)


def _field_label(cfg: FieldConfig) -> str:
    return f"f={_number(cfg.frequency):g}, A={_number(cfg.amplitude):.2f}"


# ----------------------------------------------------------------------------------------------
# Navigation trajectories
# ----------------------------------------------------------------------------------------------


def _ended_by_collision(result: dict, world: WorldConfig, length: float) -> np.ndarray:
    """Trials that neither reached the row's end nor ran out of time: they touched a plant.

    The time cap is the evaluation env's: ceil(2 * length / speed / dt) control steps."""
    robot = world.robot.nominal()
    cap = math.ceil(2.0 * length / robot.speed / robot.control_dt) * robot.control_dt
    trials = result["trials"]
    return ~trials["success"].astype(bool) & (trials["time"] < cap - 0.5 * robot.control_dt)


def _draw_corridor(ax, params: np.ndarray, seeds: np.ndarray, length: float) -> None:
    """The two rows bounding the corridor, in deviation coordinates (y - A sin(f x)), from one field."""
    p = torch.as_tensor(params[:1])
    plants = F.plants_in_box(p, torch.as_tensor(seeds[:1]), -0.5, length + 0.5)
    x, y = plants["x"].numpy(), plants["y"].numpy()
    a, f, spacing = float(p[0, F.AMPLITUDE]), float(p[0, F.FREQUENCY]), float(p[0, F.ROW_SPACING])
    deviation = y - F.sinusoid_centre(a, f, x)
    near = np.abs(deviation) < spacing
    ax.scatter(x[near], deviation[near], s=5, color="tab:green", zorder=1, label="plants (trial 1's field)")
    for side in (-1, 1):
        ax.axhline(side * spacing / 2, color="tab:green", lw=0.8, ls="--", alpha=0.6, zorder=0)
    ax.axhline(0.0, color="0.5", lw=0.8, zorder=0, label="corridor centre y = A sin(f x)")
    ax.axhspan(-spacing / 2, spacing / 2, color="tab:green", alpha=0.06, zorder=0)


def trajectory_figure(
    controllers: dict[str, Controller],
    world: WorldConfig,
    path,
    trials: int = 10,
    length: float = 10.0,
    seed: int = 0,
    fields: dict[str, FieldConfig] | None = None,
) -> dict:
    """The paper's trajectory figure: rows = fields, columns = controllers; returns their statistics.

    Each trial drives its own field (its own plant seed, as SPEC.md's protocol has it), so one top
    view cannot hold every trial's plants. Each cell therefore shows lateral deviation from the
    corridor centre, y - A sin(f x), against distance along the row x: in that frame every trial's
    rows lie at +-row_spacing/2 (dashed, the corridor shaded), and the dots are the actual plants of
    the first trial's field, to show how far the jitter reaches into the corridor. Collisions are
    marked with an x where the robot stopped.

    `controllers` maps a label to a `croprl.controllers.Controller`, each driven as it reads (a policy
    its own frames: `policy.controller(sampled=True)`, as the paper drew its trajectories from the
    stochastic policies). Every controller meets the same fields and starts (`seed`).
    Returns {controller label: {field label: {"mean_distance" (m), "rms_lateral" (m), "success"
    (fraction)}}}, from `evaluate_fields`' summaries."""
    if not controllers:
        raise ValueError("trajectory_figure needs at least one controller")
    if fields is None:
        fields = {"straight": replace(world.field, amplitude=0.0), f"curved ({_field_label(world.field)})": world.field}
    plt = _pyplot()
    rows, cols = len(fields), len(controllers)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols + 0.6, 2.6 * rows + 0.8), squeeze=False, sharex=True)
    stats: dict[str, dict] = {}
    for c, (label, controller) in enumerate(controllers.items()):
        stats[label] = {}
        for r, (name, cfg) in enumerate(fields.items()):
            result = evaluate_fields(controller, world, {name: cfg}, trials, length, seed, record=True)
            result = result[name]
            summary = result["summary"]
            stats[label][name] = {
                "mean_distance": summary["distance"]["mean"],
                "rms_lateral": summary["rms_lateral"]["mean"],
                "success": summary["success"]["mean"],
            }
            ax = axes[r, c]
            _draw_corridor(ax, result["params"], result["seeds"], length)
            poses, params = result["poses"], result["params"]
            a, f = params[:, F.AMPLITUDE], params[:, F.FREQUENCY]
            collided = _ended_by_collision(result, world, length)
            for t in range(poses.shape[1]):
                x, y = poses[:, t, 0], poses[:, t, 1]
                keep = np.isfinite(x)
                deviation = y[keep] - F.sinusoid_centre(a[t], f[t], x[keep])
                ax.plot(x[keep], deviation, lw=0.9, alpha=0.8, color=f"C{t % 10}")
                if collided[t] and keep.any():
                    ax.plot(x[keep][-1], deviation[-1], "x", color="tab:red", ms=7, mew=2, zorder=3)
            s = stats[label][name]
            ax.set_title(
                f"{label}, {name}\nsuccess {s['success']:.0%}, distance {s['mean_distance']:.1f} m, "
                f"RMS lateral {100 * s['rms_lateral']:.1f} cm",
                fontsize=8,
            )
            spacing = float(params[0, F.ROW_SPACING])
            ax.set(xlim=(0, length), ylim=(-0.8 * spacing, 0.8 * spacing))
            ax.set_ylabel("lateral deviation y - A sin(f x) (m)", fontsize=7)
            if r == rows - 1:
                ax.set_xlabel("x along the row (m)")
            ax.grid(alpha=0.25)
    axes[0, 0].plot([], [], "x", color="tab:red", mew=2, label="collision")
    axes[0, 0].legend(fontsize=6, loc="lower left")
    fig.suptitle(f"navigation trajectories: {trials} trials of a {length:g} m row ({world.name} world)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    return stats


# ----------------------------------------------------------------------------------------------
# Table 3 as box plots
# ----------------------------------------------------------------------------------------------


def _paper_value(frequency: float, amplitude: float):
    for (f, a), row in PAPER_TABLE3.items():
        if abs(f - frequency) < 1e-6 and abs(a - amplitude) < 1e-6:
            return row
    return None


def _sweep_panel(ax, entries: list[tuple[str, float, float, dict]], axis_name: str, axis_unit: str) -> None:
    """Box plots of per-trial distance for `entries` (label, f, A, result), at categorical positions."""
    positions = np.arange(len(entries))
    distances = [np.asarray(result["trials"]["distance"], dtype=float) for _, _, _, result in entries]
    ax.boxplot(distances, positions=positions, widths=0.5, showfliers=True, flierprops={"markersize": 3})
    ax.plot(positions, [d.mean() for d in distances], "D", color="tab:blue", ms=5, label="croprl (mean)")
    paper = [_paper_value(f, a) for _, f, a, _ in entries]
    have = [k for k, row in enumerate(paper) if row is not None]
    if have:
        ax.errorbar(
            positions[have] + 0.28,
            [paper[k][0] for k in have],
            yerr=[paper[k][1] for k in have],
            fmt="o",
            color="tab:orange",
            ms=5,
            capsize=2,
            lw=0.8,
            label="paper (IsaacSim, 100 m rows): mean +- std",
        )
    ticks = []
    for _, f, a, _ in entries:
        value = f if axis_name == "f" else a
        ticks.append("straight" if f == 0 and a == 0 else (f"{value:g}" if axis_name == "f" else f"{value:.2f}"))
    ax.set_xticks(positions, ticks)
    ax.set_xlim(-0.6, len(entries) - 0.4)
    ax.set_xlabel(f"{axis_name} ({axis_unit})")
    ax.set_ylabel("distance before collision (m)")
    ax.grid(alpha=0.25, axis="y")
    ax.legend(fontsize=7, loc="best")


def distance_boxplots(results: dict[str, dict], specs: dict[str, dict], path, title: str = "") -> Path:
    """Table 3 as two panels of per-trial distance box plots: against frequency (A = 0.20, f = 1.8..2.6)
    and against amplitude (f = 1.8, A = 0.20..0.24); the straight field leads both panels.

    `results` is {field label: that field's `evaluate_fields` result}; `specs` gives {"frequency",
    "amplitude"} per label. The paper's means (and stds) from `PAPER_TABLE3` stand beside each box
    whose field the paper measured. Pass the world in `title` ("Table 3, default world"): the
    results do not carry it."""
    missing = [label for label in results if label not in specs]
    if missing:
        raise ValueError(f"distance_boxplots: no frequency/amplitude spec for {missing}")
    entries = [
        (label, float(specs[label]["frequency"]), float(specs[label]["amplitude"]), result)
        for label, result in results.items()
    ]
    straight = [e for e in entries if e[2] == 0]
    by_frequency = straight + sorted((e for e in entries if abs(e[2] - 0.20) < 1e-6), key=lambda e: e[1])
    by_amplitude = straight + sorted((e for e in entries if abs(e[1] - 1.8) < 1e-6 and e[2] > 0), key=lambda e: e[2])
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    panels = ((axes[0], by_frequency, "f", "rad/m", "A = 0.20 m"), (axes[1], by_amplitude, "A", "m", "f = 1.8 rad/m"))
    for ax, chosen, name, unit, fixed in panels:
        if chosen:
            _sweep_panel(ax, chosen, name, unit)
        ax.set_title(f"distance along the row against {name} ({fixed})", fontsize=9)
    top = max((float(np.max(e[3]["trials"]["distance"])) for e in entries), default=100.0)
    for ax in axes:
        ax.set_ylim(0, 1.08 * max(top, 100.0 if any(_paper_value(e[1], e[2]) for e in entries) else top))
    trials = max((len(e[3]["trials"]["distance"]) for e in entries), default=0)
    fig.suptitle(title or f"distance before collision, {trials} trials per field", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------------------------
# Downsampling
# ----------------------------------------------------------------------------------------------


def _scans_along_centre(world: WorldConfig, cfg: FieldConfig, seed: int, xs: np.ndarray):
    """Scans from poses on the corridor centre line, heading along the row tangent, all in one field."""
    from croprl.sim.lidar import Lidar

    n = len(xs)
    params = F.sample_params([cfg], torch.zeros(n, dtype=torch.int64), torch.Generator().manual_seed(seed))
    params[:] = params[0]  # one field seen from several poses
    seeds = torch.full((n,), int(seed), dtype=torch.int64)
    x = torch.as_tensor(xs, dtype=torch.float64)
    pose = torch.stack((x, F.centre_y(params, x), torch.atan(F.centre_slope(params, x))), dim=1)
    lidar = Lidar(world.lidar)
    keys = torch.arange(n, dtype=torch.int64) + 1000 * int(seed)
    points, _ = lidar.update(params, seeds, pose, keys, row_map=world.row_map, points=True)
    return params, seeds, pose, points


def downsampling_figure(
    world: WorldConfig, path, seed: int = 0, field: FieldConfig | None = None, positions: int = 5
) -> Path:
    """The paper's downsampling figure: `positions` scans along one curved row, 0.75 m apart.

    The robot stands on the corridor centre line, heading along the row's tangent (the pose a good
    policy holds), in one field. Top: the scan's points (the middle channels the sensor returns)
    within 4 m, in the sensor frame, x forward up and y left to the left, with the stalks as
    circles and the row map's region of interest as a box. Bottom: the row map
    `croprl.rowmap.row_map` makes of those points, as the env does, in the same orientation."""
    from croprl.rowmap import row_map
    from croprl.sim.lidar import sensor_poses

    if int(positions) != positions or positions < 1:
        raise ValueError(f"downsampling_figure needs a whole number of positions >= 1, got {positions!r}")
    cfg = field or world.field
    if _number(cfg.amplitude) == 0:
        cfg = replace(cfg, amplitude=0.20, frequency=1.8)  # the figure is about a curved row
    cfg = replace(cfg, row_length=max(_number(cfg.row_length), 2.0 + 0.75 * positions + 5.0), seed=None)
    xs = 2.0 + 0.75 * np.arange(positions)
    params, seeds, pose, points = _scans_along_centre(world, cfg, seed, xs)
    maps = row_map(points, world.row_map).numpy()
    plants = F.plants_in_box(params, seeds, xs[0] - 5, xs[-1] + 5)
    sensor = sensor_poses(pose, world.lidar)
    rm = world.row_map
    plt = _pyplot()
    fig, axes = plt.subplots(2, positions, figsize=(2.3 * positions + 0.8, 6.4), squeeze=False)
    image = None
    for k in range(positions):
        x0 = float(pose[k, 0])
        sx, sy, yaw = (float(v) for v in sensor[k])
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = plants["x"].numpy() - sx, plants["y"].numpy() - sy
        px, py = c * dx + s * dy, -s * dx + c * dy  # stalks in the sensor frame
        top = axes[0, k]
        near = (np.abs(px) < 4.2) & (np.abs(py) < 4.2)
        top.scatter(py[near], px[near], s=10, facecolors="none", edgecolors="tab:green", lw=0.6, label="stalks")
        pts = points[k].numpy()
        hit = np.isfinite(pts[:, 0]) & (np.hypot(pts[:, 0], pts[:, 1]) < 4.0)
        top.scatter(pts[hit, 1], pts[hit, 0], s=0.8, color="k", label="LiDAR hits")
        top.add_patch(
            plt.Rectangle((rm.y_min, rm.x_min), rm.y_length, rm.x_length, fill=False, ls="--", color="tab:red", lw=1)
        )
        top.set(xlim=(4, -4), ylim=(-4, 4), aspect="equal", title=f"x = {x0:.2f} m", xlabel="y left (m)")
        bottom = axes[1, k]
        image = bottom.imshow(
            maps[k],
            origin="lower",
            cmap="viridis",
            vmin=0,
            vmax=1,
            extent=(rm.y_min, rm.y_min + rm.y_length, rm.x_min, rm.x_min + rm.x_length),
        )
        bottom.set(xlim=(rm.y_min + rm.y_length, rm.y_min), xlabel="y left (m)", aspect="equal")
        if k == 0:
            top.set_ylabel("x forward (m)")
            bottom.set_ylabel("x forward (m)")
            top.legend(fontsize=6, loc="lower left", markerscale=3)
    fig.colorbar(image, ax=axes[1, :].tolist(), label="occupancy o[i, j]", shrink=0.8)
    fig.suptitle(
        f"downsampling: scans along a curved row ({_field_label(cfg)}) -> {rm.cells_x} x {rm.cells_y} row maps, "
        f"ROI dashed ({world.name} world)",
        fontsize=10,
    )
    return _save(fig, path)
