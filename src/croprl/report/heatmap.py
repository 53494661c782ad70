"""Table 3 at a glance: successes by field and controller as a heat map, one panel per world and physics.

The report's sweeps are keyed `<controller>-<world>-<physics>`; each row of a sweep's table (croprl.evaluate.sweep
`rows`) carries its controller, world, physics and action mode. `panels` groups them, a panel per (world,
physics), a column per (controller, action mode) with the oracle (the robot's limit, not deployable) last;
`success_heatmap` draws them: rows the fields, colour the success rate, each cell its successes / trials and
mean distance. The page's compact tables read the same `panels`, so the figure and the tables agree.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from croprl.deploy.atomic import atomic_write
from croprl.report.figures import DPI

LIMIT = "oracle"  # the privileged planner: every other column reads against it, so it stands last
COLORMAP = "cividis"  # perceptually uniform and readable with every common colour-vision deficiency

Column = tuple[str, str]  # (controller, action mode)


def panels(tables: dict[str, list[dict]]) -> dict[tuple[str, str], dict[Column, list[dict]]]:
    """{(world, physics): {(controller, action mode): its rows, one per field}} from {sweep key: its rows},
    panels and columns in the sweeps' order, the oracle's columns last in each panel."""
    grouped: dict[tuple[str, str], dict[Column, list[dict]]] = {}
    for table in tables.values():
        for row in table:
            panel = grouped.setdefault((str(row["world"]), str(row["physics"])), {})
            panel.setdefault((str(row["controller"]), str(row["actions"])), []).append(row)
    return {
        where: dict(sorted(columns.items(), key=lambda item: item[0][0] == LIMIT))  # stable: the rest keep order
        for where, columns in grouped.items()
    }


def column_label(column: Column, modes: int, sep: str = " ") -> str:
    """`policy (sampled)`, or just `geometric` for a controller with one action mode in its panel."""
    controller, actions = column
    return f"{controller}{sep}({actions})" if modes > 1 else controller


def labels(columns, sep: str = "\n") -> list[str]:
    """Each column's label in its panel: the action mode named only where a controller has several."""
    modes = {}
    for controller, _ in columns:
        modes[controller] = modes.get(controller, 0) + 1
    return [column_label(c, modes[c[0]], sep) for c in columns]


def field_names(columns: dict[Column, list[dict]]) -> list[str]:
    """The panel's fields, in the order the sweeps ran them."""
    return list(dict.fromkeys(row["field"] for rows in columns.values() for row in rows))


def cell(row: dict) -> tuple[float, str]:
    """(success rate, `k/N · distance m`) of one field's row."""
    successes = round(float(row["success_mean"]) * int(row["trials"]))
    return float(row["success_mean"]), f"{successes}/{row['trials']} · {float(row['distance_mean']):.3g} m"


def success_heatmap(tables: dict[str, list[dict]], path) -> Path:
    """The heat map of {sweep key: its rows}: a panel per world and physics, stacked to the page's width."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grouped = panels(tables)
    if not grouped:
        raise ValueError("success_heatmap: no sweep rows to draw")
    heights = [len(field_names(columns)) for columns in grouped.values()]
    fig, axes = plt.subplots(len(grouped), 1, figsize=(8.2, 1.0 + sum(0.27 * h + 0.75 for h in heights)),
                             gridspec_kw={"height_ratios": [h + 2.8 for h in heights]}, squeeze=False)
    cmap = matplotlib.colormaps[COLORMAP]
    for ax, ((world, physics), columns) in zip(axes[:, 0], grouped.items(), strict=True):
        names = field_names(columns)
        rates = np.full((len(names), len(columns)), np.nan)
        for j, rows in enumerate(columns.values()):
            for row in rows:
                i = names.index(row["field"])
                rates[i, j], text = cell(row)
                shade = cmap(rates[i, j])[:3]
                dark = 0.2126 * shade[0] + 0.7152 * shade[1] + 0.0722 * shade[2] < 0.5
                ax.text(j, i, text, ha="center", va="center", fontsize=7.5, color="white" if dark else "black")
        image = ax.imshow(np.ma.masked_invalid(rates), cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
        ax.set_xticks(range(len(columns)), labels(columns), fontsize=8)
        ax.xaxis.tick_top()
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.tick_params(length=0)
        ax.set_title(f"{world} world, {physics} physics", fontsize=9, loc="left")
    first = next(row for table in tables.values() for row in table)
    worlds = ", ".join(dict.fromkeys(f"{world} ({physics})" for world, physics in grouped))
    fig.suptitle(f"Table 3 successes by field and controller: {worlds}\n"
                 f"colour: success rate; cells: successes / trials · mean distance along a {first['length']:g} m row",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.9, 1 - 0.15 / fig.get_figheight()))  # a little air under the title
    bar = fig.colorbar(image, cax=fig.add_axes((0.92, 0.3, 0.02, 0.4)))
    bar.set_label("success rate", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    return _save_small(fig, Path(path))


def _save_small(fig, path: Path) -> Path:
    """The PNG in 256 colours: a third of the bytes (flat cells and text), the same picture."""
    import matplotlib.pyplot as plt
    from PIL import Image

    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=DPI)
    finally:
        plt.close(fig)
    buffer.seek(0)
    with Image.open(buffer) as image, atomic_write(path) as handle:  # whole or absent, as the report's tables
        image.convert("RGB").quantize(colors=256).save(handle, format="PNG", optimize=True)
    return path
