"""`croprl replay`: run an exported policy over a recording, scan by scan, as the robot would have.

Writes per-scan commands to CSV (scan, stamp, v, omega, and where it stopped the stop's code and
reason, `croprl.deploy.reasons`) and, where matplotlib is installed (not on the robot), a GIF of the
row maps beside the omega trace. The recording's stamps drive the watchdog, so a gap in the
recording restarts the history exactly as it would on the robot, and a message that does not
decode is a stop, as the node makes it.
"""

from __future__ import annotations

import csv
import sys
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from croprl.deploy.atomic import AtomicFiles, atomic_write, check_writable
from croprl.deploy.follower import Command, RowFollower
from croprl.deploy.reasons import UNDECODABLE, code_of
from croprl.deploy.recordings import read_scans


@dataclass
class ReplayStep:
    index: int
    stamp: float  # s
    command: Command
    stop_reason: str | None
    row_map: np.ndarray | None  # the map this scan gave (None where the scan was unusable)


def replay(
    recording: str | Path, follower: RowFollower, topic: str | None = None, notes: Callable[[str], None] | None = None
) -> Iterator[ReplayStep]:
    """What the robot would have commanded, scan by scan; a message that does not decode is a stop, as on the node."""
    for index, scan in enumerate(read_scans(recording, topic, strict=False, notes=notes)):
        if scan.error is not None:
            command = follower.stop(f"{UNDECODABLE}: {scan.error}")
        else:
            command = follower.step(scan.cloud, stamp=scan.stamp)
        used = follower.stop_reason is None
        yield ReplayStep(index, scan.stamp, command, follower.stop_reason, follower.last_map if used else None)


def write_csv(steps: list[ReplayStep], path: Path) -> None:
    with atomic_write(path, "w", newline="") as handle:
        out = csv.writer(handle)
        out.writerow(["scan", "stamp_s", "v_mps", "omega_radps", "stop_code", "stop_reason"])
        for s in steps:
            command = (f"{s.stamp:.9f}", f"{s.command.v:.6f}", f"{s.command.omega:.9f}")
            out.writerow([s.index, *command, code_of(s.stop_reason) or "", s.stop_reason or ""])


def write_gif(steps: list[ReplayStep], follower: RowFollower, path: Path, max_frames: int = 150, fps: int = 10) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    rm = follower.config.row_map
    omega = np.array([s.command.omega for s in steps])
    limit = follower.config.omega_max
    frames = np.unique(np.linspace(0, len(steps) - 1, min(max_frames, len(steps))).round().astype(int))
    fig, (ax_map, ax_omega) = plt.subplots(1, 2, figsize=(8, 4), gridspec_kw={"width_ratios": [1, 1.4]})
    extent = (rm.y_min, rm.y_min + rm.y_length, rm.x_min, rm.x_min + rm.x_length)
    image = ax_map.imshow(np.zeros(rm.shape), origin="lower", extent=extent, vmin=0, vmax=1, cmap="Greens")
    ax_map.invert_xaxis()  # +y is to the robot's left: draw it on the left
    ax_map.set_xlabel("y (m, left)")
    ax_map.set_ylabel("x (m, forward)")
    ax_omega.plot(np.arange(len(steps)), omega, lw=1, color="0.5")
    marker = ax_omega.plot([0], [omega[0]], "o", color="C3")[0]
    ax_omega.set_ylim(-1.05 * limit, 1.05 * limit)
    ax_omega.set_xlabel("scan")
    ax_omega.set_ylabel("omega (rad/s)")
    title = fig.suptitle("")
    fig.tight_layout()

    def draw(k):
        s = steps[k]
        image.set_data(s.row_map if s.row_map is not None else np.zeros(rm.shape))
        marker.set_data([k], [omega[k]])
        status = (
            f"STOP: {s.stop_reason[:60]}"
            if s.stop_reason
            else f"v {s.command.v:.3f} m/s, omega {s.command.omega:+.3f} rad/s"
        )
        title.set_text(f"scan {s.index} at {s.stamp:.2f} s: {status}")
        return image, marker, title

    try:
        with AtomicFiles() as files:  # matplotlib's writer wants a path: a temporary one, renamed when whole
            FuncAnimation(fig, draw, frames=frames, blit=False).save(files.path(path), writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)


def run(args) -> int:
    follower = RowFollower(args.policy, row_spacing=args.row_spacing)
    recording = Path(args.recording)
    out = Path(args.out) if args.out else recording.parent / f"{recording.with_suffix('').name}-replay"
    check_writable(out.parent / f"{out.name}.csv", "--out")  # before the replay, not after it
    steps = list(replay(args.recording, follower, args.topic, notes=lambda note: print(f"checked {note}")))
    if not steps:
        raise ValueError(f"{args.recording} holds no scans on {args.topic or 'any PointCloud2 topic'}")
    csv_path, gif_path = out.parent / f"{out.name}.csv", out.parent / f"{out.name}.gif"
    write_csv(steps, csv_path)
    stops = Counter(code_of(s.stop_reason) for s in steps if s.stop_reason is not None)
    why = f" ({', '.join(f'{code} {n}' for code, n in stops.most_common())})" if stops else ""
    print(f"wrote {csv_path}: {len(steps)} scans, {sum(stops.values())} stops{why}")
    if args.no_gif:
        return 0
    if not _have_matplotlib():  # the robot install has none; the CSV is the result, the GIF a picture of it
        print(f"no {gif_path}: the GIF needs matplotlib (pip install matplotlib, or pass --no-gif)", file=sys.stderr)
        return 0
    write_gif(steps, follower, gif_path, max_frames=args.gif_frames)
    print(f"wrote {gif_path}")
    return 0


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True
