"""`croprl report` end to end, on tiny rows with an untrained actor: every section and figure is there."""

from __future__ import annotations

from croprl.cli import main
from test_figures import checkpoint  # noqa: F401  (the module-scoped untrained-actor fixture)


def test_report_has_every_table_and_figure(checkpoint, tmp_path):  # noqa: F811
    out = tmp_path / "report"
    code = main(["report", "--policy", str(checkpoint), "--no-history-policy", str(checkpoint), "--robust-policy",
                 str(checkpoint), "--logs", str(tmp_path / "logs"), "--trials", "1", "--length", "2",
                 "--out", str(out)])
    assert code == 0
    page = (out / "REPORT.md").read_text()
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
