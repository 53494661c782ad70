"""`croprl play`: one evaluation episode of a trained policy, rendered as a GIF.

Each frame shows, left, a top view that follows the robot (stalks, the corridor centre line, the
robot's footprint, the LiDAR hits of that control step in the world frame); middle, the newest row
map the policy read; right, the commanded yaw rate omega so far. The episode is SPEC.md's
evaluation episode (start at x = 0, run to the row's end, a collision or the time cap), one frame per
control step (10 Hz), so `fps=10` plays in real time.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from croprl.config_spec import SEED, check_value, number
from croprl.deploy.atomic import atomic_write, check_writable
from croprl.policy.checkpoint import CheckpointError
from croprl.sim import field as F
from croprl.sim.top_view import VIEW_AHEAD, TopView, plants_near, world_hits
from croprl.world import WorldConfig, load_world

__all__ = ["play", "CheckpointError"]

# m: Table 3's row length. Every frame (about 0.25 MB, 18 per m) is held until the GIF is written,
# so a longer row is gigabytes of memory and minutes of rendering
MAX_LENGTH = 100.0
MAX_FPS = 100.0  # a GIF's frame delays are whole hundredths of a second
DPI = 80


def _world(loaded, world_name: str | None, field_overrides: dict | None) -> WorldConfig:
    """The run's world as its checkpoint saved it (or the world `world_name` names, a built-in or a
    file), with `field_overrides` on its field."""
    # the row map is the policy's own preprocessing, whichever world it drives in
    world = replace(load_world(world_name), row_map=loaded.inputs.row_map) if world_name else loaded.world
    try:
        world.field = replace(world.field, **(field_overrides or {}))
    except TypeError as error:  # an unknown FieldConfig parameter
        raise ValueError(f"bad field override: {error}") from error
    return world


def _rollout(loaded, world: WorldConfig, length: float, seed: int, sampled: bool) -> dict:
    """Drive one evaluation episode; per control step the pose, world-frame hits, row map and omega."""
    from croprl.evaluate.protocol import rollout
    from croprl.rowmap import row_map
    from croprl.sim.env import CropRowEnv, EnvConfig

    field = replace(world.field, row_length=float(length), seed=None)
    env = CropRowEnv(
        EnvConfig(
            num_envs=1,
            world=world,
            fields=(field,),
            inputs=loaded.inputs,
            mode="eval",
            expose_points=True,
            seed=seed,
        )
    )
    steps: dict[str, list] = {"pose": [], "hits": [], "row_map": [], "omega": []}

    def record(omega: float):
        pose = env.pose[:1].cpu()
        points = env.last_points[0].cpu().numpy()
        steps["pose"].append(pose[0].numpy().copy())
        steps["hits"].append(world_hits(pose[0], points, world.lidar))
        if env.inputs.observation == "row_map":
            steps["row_map"].append(env.history[0, -1].cpu().numpy().copy())
        else:  # a raw-point policy: show the row map its scan would have made
            steps["row_map"].append(row_map(points, world.row_map, float(env.params[0, F.ROW_SPACING])))
        steps["omega"].append(omega)

    record(0.0)
    for step in rollout(env, loaded.controller(sampled, seed=seed)):
        record(float(step.omega[0]))
    outcome = "reached the row's end" if bool(env.success[0]) else "collided" if bool(env.collided[0]) else "timed out"
    return {
        **{k: np.asarray(v) for k, v in steps.items() if k != "hits"},
        "hits": steps["hits"],
        "params": env.params[:1].cpu(),
        "seeds": env.seeds[:1].cpu(),
        "dt": env.dt,
        "outcome": outcome,
    }


def _run_name(checkpoint: Path) -> str:
    """runs/<run>/checkpoints/best.pt -> "<run>/best.pt": the run is what a reader recognises."""
    run = checkpoint.parent.parent if checkpoint.parent.name == "checkpoints" else checkpoint.parent
    return f"{run.name}/{checkpoint.name}"


def _render(episode: dict, world: WorldConfig, title: str, length: float) -> list:
    """One PIL image per control step.

    The axes are drawn once and each frame blits only what moves: redrawing ticks and labels was
    three quarters of the time. For that the top view (`croprl.sim.top_view`) keeps fixed limits in
    coordinates relative to the robot, which is what "following" means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    params, seeds = episode["params"], episode["seeds"]
    plant_xy = plants_near(params, seeds, -VIEW_AHEAD, length + VIEW_AHEAD)
    a, f = float(params[0, F.AMPLITUDE]), float(params[0, F.FREQUENCY])
    rm, robot = world.row_map, world.robot.nominal()
    times = np.arange(len(episode["omega"])) * episode["dt"]

    fig, (top, middle, right) = plt.subplots(1, 3, figsize=(11, 3.6), gridspec_kw={"width_ratios": [1.5, 1, 1.3]})
    view = TopView(top, robot.length, robot.width, animated=True)
    image = middle.imshow(
        episode["row_map"][0],
        origin="lower",
        cmap="viridis",
        vmin=0,
        vmax=1,
        extent=(rm.y_min, rm.y_min + rm.y_length, rm.x_min, rm.x_min + rm.x_length),
        animated=True,
    )
    middle.set(
        xlim=(rm.y_min + rm.y_length, rm.y_min),
        aspect="equal",
        xlabel="y left (m)",
        ylabel="x forward (m)",
        title="row map (policy input)",
    )
    (line,) = right.plot([], [], color="tab:purple", animated=True)
    (now,) = right.plot([], [], "o", color="tab:purple", ms=4, animated=True)
    limit = robot.omega_max * 1.05
    right.set(
        xlim=(0, max(times[-1], 1.0)),
        ylim=(-limit, limit),
        xlabel="time (s)",
        ylabel="commanded omega (rad/s)",
        title="yaw-rate command",
    )
    right.axhline(0, color="0.7", lw=0.6)
    right.grid(alpha=0.25)
    fig.tight_layout(rect=(0, 0, 1, 0.88))
    heading = fig.text(0.5, 0.985, "", ha="center", va="top", fontsize=9, animated=True)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)

    frames, n = [], len(times)
    report = max(1, n // 10)
    for k in range(n):
        pose = episode["pose"][k]
        x, y = float(pose[0]), float(pose[1])
        view.show(pose, plant_xy, episode["hits"][k], a, f)
        image.set_data(episode["row_map"][k])
        line.set_data(times[: k + 1], episode["omega"][: k + 1])
        now.set_data(times[k : k + 1], episode["omega"][k : k + 1])
        status = f", {episode['outcome']}" if k == n - 1 else ""
        heading.set_text(f"{title}\nt = {times[k]:.1f} s, robot at x = {x:.2f} m, y = {y:+.2f} m{status}")
        fig.canvas.restore_region(background)
        for artist in view.artists:
            top.draw_artist(artist)
        middle.draw_artist(image)
        right.draw_artist(line)
        right.draw_artist(now)
        fig.draw_artist(heading)
        rgb = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3])
        frames.append(rgb.quantize(colors=64, method=Image.Quantize.FASTOCTREE))
        if (k + 1) % report == 0 or k == n - 1:
            print(f"play: rendered frame {k + 1}/{n}", flush=True)
    plt.close(fig)
    return frames


def play(
    checkpoint,
    out="play.gif",
    world_name: str | None = None,
    field_overrides: dict | None = None,
    length: float = 20.0,
    seed: int = 0,
    sampled: bool = False,
    fps: int = 10,
) -> Path:
    """Render one evaluation episode of the policy in `checkpoint` (a run directory or .pt) as a GIF.

    The world is the run's training world and field unless `world_name` or `field_overrides`
    ({"frequency": f, "amplitude": A, ...}) say otherwise; `sampled` samples actions from the
    policy's Gaussian (as the paper evaluated) instead of taking its mean. A missing or foreign
    checkpoint raises `CheckpointError` (a ValueError)."""
    from croprl.policy.controller import load_policy

    check_value("--length (m, the row)", length, number(above=0.0, at_most=MAX_LENGTH))
    check_value("--seed", seed, SEED)
    check_value("fps", fps, number(above=0.0, at_most=MAX_FPS))
    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise ValueError(f"--out {out}: play writes an animated GIF; give a path ending in .gif")
    check_writable(out, "--out")  # before the episode and its rendering, not after them
    loaded = load_policy(checkpoint, world=world_name)  # the world a plain rsl-rl checkpoint is read in
    world = _world(loaded, world_name, field_overrides)
    print(f"play: {loaded.path}, {world.name} world, {length:g} m row, {'sampled' if sampled else 'mean'} actions")
    episode = _rollout(loaded, world, length, seed, sampled)
    print(f"play: {episode['outcome']} after {len(episode['omega']) - 1} control steps; rendering", flush=True)
    field_text = (
        f"f={float(episode['params'][0, F.FREQUENCY]):g} rad/m, A={float(episode['params'][0, F.AMPLITUDE]):.2f} m"
    )
    title = f"{_run_name(Path(loaded.path))}: {field_text} ({world.name} world)"
    frames = _render(episode, world, title, length)
    with atomic_write(out) as handle:
        frames[0].save(
            handle, format="GIF", save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0
        )
    print(f"play: wrote {out} ({len(frames)} frames, {out.stat().st_size / 1e6:.1f} MB)")
    return out
