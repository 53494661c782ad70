"""Learning curves from a run's TensorBoard events: return, distance and evaluation against env steps.

Two generations of logs: croprl's own training loop wrote train/mean_return, train/distance and
eval/... against environment steps (the committed report/logs); on rsl-rl's runner a run writes
rsl-rl's tags (Train/mean_reward, Episode/distance) and croprl's Eval/... against iterations, and
Perf/total_env_steps says how many environment steps each iteration ended at.
"""

from __future__ import annotations

from pathlib import Path

from croprl.deploy.atomic import atomic_write

# curve: (its tag in the older logs, its tag on rsl-rl's runner)
CURVES = {
    "return": ("train/mean_return", "Train/mean_reward"),
    "distance": ("train/distance", "Episode/distance"),
    "eval_sampled_distance": ("eval/sampled_distance", "Eval/sampled_distance"),
    "eval_deterministic_distance": ("eval/deterministic_distance", "Eval/deterministic_distance"),
}
ENV_STEPS = "Perf/total_env_steps"


def read_scalars(run_dir: str | Path) -> dict[str, tuple[list[float], list[float]]]:
    """{tag: (steps, values)} from the TensorBoard events in `run_dir`, steps as each tag was written."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = Path(run_dir)
    if not any(run_dir.glob("events.out.tfevents*")):
        raise ValueError(f"{run_dir} holds no TensorBoard events (is it a croprl run directory?)")
    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {
        tag: ([e.step for e in acc.Scalars(tag)], [e.value for e in acc.Scalars(tag)]) for tag in acc.Tags()["scalars"]
    }


def read_curves(run_dir: str | Path) -> dict[str, tuple[list[int], list[float]]]:
    """{curve (a key of CURVES): (environment steps, values)}, from logs of either generation."""
    scalars = read_scalars(run_dir)
    at = None
    if ENV_STEPS in scalars:
        at = {it: int(round(steps)) for it, steps in zip(*scalars[ENV_STEPS], strict=True)}
    curves = {}
    for name, (old, new) in CURVES.items():
        if at is not None and new in scalars:
            iterations, values = scalars[new]
            curves[name] = ([at[it] for it in iterations], values)
        elif old in scalars:
            curves[name] = scalars[old]
    return curves


def plot_learning_curves(runs: dict[str, str | Path], path: str | Path, title: str = "") -> Path:
    """One figure: mean training return, training distance, and periodic evaluation distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for k, (label, run_dir) in enumerate(runs.items()):
        s = read_curves(run_dir)
        color = f"C{k}"
        for ax, name in zip(axes[:2], ("return", "distance"), strict=True):
            if name in s:
                ax.plot(*s[name], color=color, label=label)
        for mode, style in (("sampled", "-"), ("deterministic", ":")):
            if (name := f"eval_{mode}_distance") in s:
                axes[2].plot(*s[name], style, color=color, marker=".", label=f"{label}, {mode}")
    axes[0].set(title="mean episode return", xlabel="environment steps")
    axes[1].set(title="training episode distance (m)", xlabel="environment steps")
    axes[2].set(title="periodic evaluation: distance (m)", xlabel="environment steps")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_time_to_quality(json_path: str | Path, path: str | Path) -> Path:
    """Table 3 successes of a run's snapshots against wall time since launch (scripts/time_to_quality.py)."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = json.loads(Path(json_path).read_text())
    points = data["points"]
    minutes = [p["wall_s"] / 60 for p in points]
    total = data["trials"] * len(points[0]["per_field"]) if points else 0
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    ax.plot(minutes, [p["successes"] for p in points], marker="o", label="policy snapshot, mean actions")
    if data.get("oracle") is not None:
        ax.axhline(data["oracle"], color="k", linestyle=":", label="oracle (the robot's limit)")
    ax.axvline(30, color="C3", linestyle="--", alpha=0.6, label="30 min budget")
    ax.set(xlabel="wall time since launch (min)", ylabel=f"Table 3 successes (of {total})", ylim=(0, total * 1.05),
           title=f"time to quality: {data['world']} world, {data['trials']} trials x {data['length']:g} m per field")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_write(path) as handle:  # a report's figure is whole or absent, as its tables
            fig.savefig(handle, format=path.suffix[1:].lower() or "png", dpi=100)
    finally:
        plt.close(fig)
    return path
