"""`croprl eval`: the Table 3 sweep, its field lists, its tables and its errors."""

import csv

import pytest
import torch

from croprl.cli import main
from croprl.evaluate import sweep as S
from croprl.world.field import FieldConfig


def test_table3_is_the_papers_ten_fields_with_their_values():
    fields = S.table3_fields(FieldConfig())
    assert len(fields) == 10
    pairs = {(f.frequency, f.amplitude) for f in fields.values()}
    assert (2.6, 0.20) in pairs and (1.8, 0.24) in pairs and (0.0, 0.0) in pairs
    for field in fields.values():
        assert S.paper_values(field, FieldConfig()) is not None
    assert S.paper_values(fields["f=2.4, A=0.20"], FieldConfig())[0] == 21.05


def test_the_papers_values_stand_only_beside_table_3s_fields():
    """Table 3's fields are the world's own field with the table's (f, A) and nothing else changed: a field
    with more jitter or more leaves is another field, whatever its f and A, and gets no paper value."""
    from croprl.world import make_world

    base = FieldConfig()
    fields = S.parse_fields("f=2.0,A=0.2; f=2.0,A=0.2,jitter=0.06; f=2.0,A=0.2,leaves=10; f=2.0,A=0.25", base)
    papers = [S.paper_values(f, base) for f in fields.values()]
    assert papers[0][0] == 44.99 and papers[1:] == [None, None, None]  # the last is no (f, A) of the table's
    assert S.paper_values(FieldConfig(frequency=2.0 + 1e-12, amplitude=0.2), base)[0] == 44.99  # float tolerance
    assert S.paper_values(FieldConfig(frequency=3.0, amplitude=0.0), base)[0] == 100.0  # A = 0: the straight row
    clean = make_world("clean").field  # bare stalks: the clean world's own field, so its Table 3 is the paper's
    assert all(S.paper_values(f, clean) is not None for f in S.table3_fields(clean).values())
    assert S.paper_values(S.table3_fields(base)["straight"], clean) is None  # leaves, judged in the clean world
    wide = FieldConfig(row_spacing=0.9)  # a world of 0.9 m rows is not the plantation the paper measured
    assert all(S.paper_values(f, wide) is None for f in S.table3_fields(wide).values())
    ranged = FieldConfig(frequency=(1.8, 2.6))
    assert S.paper_values(ranged, ranged) is None


def test_field_lists_from_the_command_line():
    fields = S.parse_fields("straight; f=2.0, A=0.2; row_spacing=0.8; gaps=0.2", FieldConfig())
    assert list(fields) == ["straight", "f=2.0, A=0.2", "row_spacing=0.8", "gaps=0.2"]
    assert fields["row_spacing=0.8"].row_spacing == 0.8
    assert fields["gaps=0.2"].gap_prob == 0.2
    assert S.paper_values(fields["row_spacing=0.8"], FieldConfig()) is None  # not a field of the paper's table
    bad_lists = (("", "empty"), ("q=3", "cannot read"), ("f=fast", "not a number"), ("spacing=-1", "row_spacing"))
    for bad, message in bad_lists:
        with pytest.raises(ValueError, match=message):
            S.parse_fields(bad, FieldConfig())


def test_eval_of_the_geometric_controller_writes_csv_markdown_and_config(tmp_path, capsys):
    out = tmp_path / "sweep"
    code = main(["eval", "--controller", "geometric", "--fields", "straight; f=2.0,A=0.2", "--trials", "2",
                 "--length", "3", "--out", str(out)])
    assert code == 0
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [r["field"] for r in rows] == ["straight", "f=2.0, A=0.2"]
    assert float(rows[0]["success_mean"]) == 1.0 and float(rows[0]["distance_mean"]) == pytest.approx(3.0)
    assert rows[0]["paper_distance_mean"] == "100.0" and rows[1]["paper_distance_mean"] == "44.99"
    assert {"distance_ci95", "rms_lateral_std", "time_mean", "path_length_mean"} <= set(rows[0])
    text = (out / "sweep.md").read_text()
    assert "paper distance (m)" in text and "| straight | 2/2 |" in text
    printed = capsys.readouterr().out
    assert "sweep took" in printed and "100 % done" in printed  # the progress lines reach the end


def test_eval_errors_name_what_is_wrong(tmp_path, capsys):
    assert main(["eval", "--policy", str(tmp_path / "missing.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    assert main(["eval", "--policy", str(foreign)]) == 2
    assert "not a croprl checkpoint" in capsys.readouterr().err
    assert main(["eval", "--controller", "geometric", "--fields", " "]) == 2
    assert "--fields is empty" in capsys.readouterr().err
    assert main(["eval", "--controller", "autopilot"]) == 2
    assert "unknown controller" in capsys.readouterr().err
    assert main(["eval", "--controller", "geometric", "--length", "0"]) == 2
    assert "--length (m, the row) must be a finite number in (0, 10000], got 0.0" in capsys.readouterr().err
    assert main(["eval", "--controller", "geometric", "--seed", str(2**64)]) == 2  # torch's overflow before
    assert "--seed must be a whole number in [0, 2**63)" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(["eval", "--controller", "geometric", "--device", "cuda"]) == 2
        assert "no CUDA device" in capsys.readouterr().err


def test_a_policy_judged_in_another_world_reads_its_own_row_map(tmp_path):
    """A policy's row map is its preprocessing, not the world's: one trained on maps in units of the
    row spacing, judged in the `clean` world (the paper's fixed cells, and no range noise so that
    the maps can be drawn again here), still gets its own maps, drawn at each trial's row spacing."""
    from croprl.evaluate.protocol import evaluation_env
    from croprl.learn.random_policy import small_checkpoint
    from croprl.policy.controller import load_policy
    from croprl.rowmap import row_map
    from croprl.sim import field as F
    from croprl.world import make_world

    checkpoint = small_checkpoint(tmp_path / "policy.pt", row_map={"spacing_reference": 0.70})
    controller = load_policy(checkpoint).controller(sampled=False)
    judge = make_world("clean")
    own = controller.inputs.row_map
    assert judge.row_map.spacing_reference is None and own.spacing_reference == 0.70
    fields = {"0.90 m rows": FieldConfig(row_spacing=0.90, amplitude=0.0)}
    env, _ = evaluation_env(controller, judge, fields, trials=2, length=5.0, seed=0)
    assert env.cfg.world.row_map == own and env.inputs == controller.inputs
    env.reset()
    with torch.inference_mode():
        points, _ = env.lidar.update(env.params, env.seeds, env.pose, torch.arange(2), points=True)
    fixed = row_map(points, judge.row_map)
    assert torch.equal(env.history[:, -1], row_map(points, own, env.params[:, F.ROW_SPACING]))
    assert not torch.equal(env.history[:, -1], fixed)
