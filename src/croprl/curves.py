"""Learning curves from a run's TensorBoard events: return, distance and evaluation against env steps."""

from __future__ import annotations

from pathlib import Path


def read_scalars(run_dir: str | Path) -> dict[str, tuple[list[float], list[float]]]:
    """{tag: (env steps, values)} from the TensorBoard events in `run_dir`."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = Path(run_dir)
    if not any(run_dir.glob("events.out.tfevents*")):
        raise ValueError(f"{run_dir} holds no TensorBoard events (is it a croprl run directory?)")
    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {
        tag: ([e.step for e in acc.Scalars(tag)], [e.value for e in acc.Scalars(tag)]) for tag in acc.Tags()["scalars"]
    }


def plot_learning_curves(runs: dict[str, str | Path], path: str | Path, title: str = "") -> Path:
    """One figure: mean training return, training distance, and periodic evaluation distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for k, (label, run_dir) in enumerate(runs.items()):
        s = read_scalars(run_dir)
        color = f"C{k}"
        for ax, tag in zip(axes[:2], ("train/mean_return", "train/distance"), strict=True):
            if tag in s:
                ax.plot(s[tag][0], s[tag][1], color=color, label=label)
        for tag, style in (("eval/sampled_distance", "-"), ("eval/deterministic_distance", ":")):
            if tag in s:
                axes[2].plot(
                    s[tag][0], s[tag][1], style, color=color, marker=".", label=f"{label}, {tag.split('/')[1][:-9]}"
                )
    axes[0].set(title="mean episode return", xlabel="environment steps")
    axes[1].set(title="training episode distance (m)", xlabel="environment steps")
    axes[2].set(title="periodic evaluation: distance (m)", xlabel="environment steps")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
