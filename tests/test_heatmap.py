"""croprl.report.heatmap: Table 3's successes by field and controller, a panel per world and physics."""

from __future__ import annotations

from PIL import Image

from croprl.evaluate import sweep as S
from croprl.report import heatmap
from croprl.world.field import FieldConfig


def sweep_rows(controller: str, world: str, physics: str, modes=("deterministic",), successes: int = 15,
               fields: dict | None = None, base: FieldConfig | None = None) -> list[dict]:
    """A sweep's table as `croprl report` writes it, with `successes` of 15 trials and 6.5 m per success."""
    base = base or FieldConfig()
    fields = fields or S.table3_fields(base)
    summary = {m: {"mean": 0.0, "std": 0.0, "ci95": 0.0} for m in S.METRICS}
    summary["success"]["mean"], summary["distance"]["mean"] = successes / 15, 6.5 * successes
    results = {mode: {name: {"summary": summary} for name in fields} for mode in modes}
    meta = {"controller": controller, "world": world, "physics": physics, "trials": 15, "length": 100.0, "seed": 0}
    return S.rows({"results": results}, fields, meta, base)


def report_tables() -> dict[str, list[dict]]:
    tables = {}
    for world, physics in (("default", "kinematic"), ("clean", "kinematic"), ("default", "mujoco")):
        tables[f"oracle-{world}-{physics}"] = sweep_rows("oracle", world, physics)  # run first, drawn last
        tables[f"policy-{world}-{physics}"] = sweep_rows("policy", world, physics, ("sampled", "deterministic"), 9)
        tables[f"geometric-{world}-{physics}"] = sweep_rows("geometric", world, physics, successes=0)
    return tables


def test_a_panel_per_world_and_physics_with_the_oracle_last():
    grouped = heatmap.panels(report_tables())
    assert list(grouped) == [("default", "kinematic"), ("clean", "kinematic"), ("default", "mujoco")]
    columns = grouped[("clean", "kinematic")]
    assert list(columns) == [("policy", "sampled"), ("policy", "deterministic"), ("geometric", "deterministic"),
                             ("oracle", "deterministic")]
    assert heatmap.labels(columns, " ") == ["policy (sampled)", "policy (deterministic)", "geometric", "oracle"]
    assert heatmap.field_names(columns) == list(S.table3_fields(FieldConfig()))
    assert heatmap.cell(columns[("policy", "sampled")][0]) == (0.6, "9/15 · 58.5 m")


def test_the_heat_map_is_a_png_the_page_can_show(tmp_path):
    path = heatmap.success_heatmap(report_tables(), tmp_path / "heat.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size < 300_000  # it goes into the repository with the report
    with Image.open(path) as image:
        assert 800 <= image.width <= 1000  # the page's width: shown at its own size, its 7.5 pt text readable
        assert image.height > 3 * 300  # three panels of ten fields, none squashed
