"""`croprl report` end to end, on tiny rows with an untrained actor: every section and figure is there."""

from __future__ import annotations

from croprl.cli import main
from test_figures import checkpoint  # noqa: F401  (the module-scoped untrained-actor fixture)
from test_heatmap import sweep_rows


def test_report_has_every_table_and_figure(checkpoint, tmp_path, capsys):  # noqa: F811
    out = tmp_path / "report"
    code = main(["report", "--policy", str(checkpoint), "--no-history-policy", str(checkpoint), "--robust-policy",
                 str(checkpoint), "--logs", str(tmp_path / "logs"), "--trials", "1", "--length", "2",
                 "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    # 4 controllers x 3 worlds, each sweep announced with how far the report is
    assert "croprl report: sweep 1 of 12: policy-default-kinematic, 10 fields x 1 trials x 2 m ... (" in printed
    assert "ETA after the first sweep" in printed and "croprl report: sweep 12 of 12: robust-rough-kinematic" in printed
    page = (out / "REPORT.md").read_text()
    # the heat map first: the page's first figure, before the setup and every table
    assert page.index("![") == page.index("![Table 3 successes") < page.index("## Setup") < page.index("|")
    assert "](figures/table3_heatmap.png)" in page and (out / "figures" / "table3_heatmap.png").is_file()
    compact = page[page.index("## Table 3:"):page.index("## policy-default-kinematic")]
    assert compact.count("### ") == 3  # a table per world (and physics), each of at most 8 columns
    for line in (line for line in compact.splitlines() if line.startswith("|")):
        assert line.count("|") - 1 <= 8, line
    default = compact[compact.index("### default world"):compact.index("### clean world")]
    assert default.splitlines()[2] == ("| field | paper (IsaacSim, 100 m) | policy (sampled) | policy (deterministic) "
                                       "| geometric | robust (sampled) | robust (deterministic) | oracle |")
    assert "| f=2.4, A=0.20 | 21.05 |" in default  # Table 3's fields: the paper's value beside ours
    sections = ("## Setup", "## Table 3", "## policy-default-kinematic", "## geometric-clean-kinematic",
                "## oracle-clean-kinematic", "## robust-default-kinematic", "## robust-rough-kinematic",
                "## oracle-rough-kinematic", "Robust policy:", "## Timing", "## How this simulator differs",
                "Not redrawn", "NOT deployable")
    for section in sections:
        assert section in page, section
    for figure in ("trajectories", "boxplots_policy", "boxplots_geometric", "downsampling"):
        assert (out / "figures" / f"{figure}.png").is_file(), figure
        assert f"figures/{figure}.png" in page
    assert "training_curves.png" not in page  # no training logs: no curves, and nothing pretends otherwise
    assert (out / "sweeps" / "policy-default-kinematic" / "sweep.csv").is_file()


def test_report_refuses_a_missing_policy(checkpoint, tmp_path, capsys):  # noqa: F811
    assert main(["report", "--policy", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "r")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "r" / "REPORT.md").exists()
    empty = tmp_path / "logs" / "baseline"
    empty.mkdir(parents=True)
    args = ["report", "--policy", str(checkpoint), "--logs", str(tmp_path / "logs"), "--out", str(tmp_path / "r")]
    assert main(args) == 2
    assert "holds no TensorBoard events" in capsys.readouterr().err  # before any sweep runs


def test_the_curves_caption_says_whether_the_budgets_are_equal(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    from croprl.report.build import _budgets

    for setting, steps in (("baseline", 3), ("no-history", 3), ("no-downsampling", 1)):
        with SummaryWriter(tmp_path / setting) as writer:
            for k in range(1, steps + 1):
                writer.add_scalar("train/mean_return", float(k), k * 6144)
    runs = {name: tmp_path / name for name in ("baseline", "no-history", "no-downsampling")}
    assert _budgets(runs) == {"baseline": 18432, "no-history": 18432, "no-downsampling": 6144}


def test_the_papers_column_stands_only_beside_table_3s_fields():
    """The compact table of a sweep whose fields are not all Table 3's: the paper's value for those that are,
    a dash for a field with more jitter (another field, whatever its f and A); the oracle last, as run first."""
    from croprl.evaluate import sweep as S
    from croprl.report.build import _comparison
    from croprl.world.field import FieldConfig

    fields = S.parse_fields("f=2.0,A=0.2; f=2.0,A=0.2,jitter=0.06", FieldConfig())
    tables = {f"{who}-default-kinematic": (sweep_rows(who, "default", "kinematic", fields=fields), None)
              for who in ("oracle", "geometric")}
    lines = _comparison(tables)
    assert "| field | paper (IsaacSim, 100 m) | geometric | oracle |" in lines
    assert "| f=2.0, A=0.2 | 44.99 | 97.50 (15/15) | 97.50 (15/15) |" in lines
    assert "| f=2.0, A=0.2, jitter=0.06 | – | 97.50 (15/15) | 97.50 (15/15) |" in lines


def test_the_progress_line_counts_the_sweeps_and_estimates_the_rest():
    from croprl.report.build import progress_line

    assert progress_line(1, 16, "policy-default-kinematic", 0.4) == (
        "croprl report: sweep 1 of 16: policy-default-kinematic ... (0 s elapsed, ETA after the first sweep)")
    # two sweeps took 2 min: 14 left at a minute each
    assert progress_line(3, 16, "oracle-default-kinematic", 120.0).endswith("(2 min 00 s elapsed, ETA 14 min 00 s)")
