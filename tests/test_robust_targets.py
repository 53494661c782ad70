"""scripts/robust_targets.py, issue 13's benchmark, end to end on 2 m rows with an untrained actor."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import torch
from tensordict import TensorDict

from croprl.learn.symmetry import mirror_row_maps
from test_figures import checkpoint  # noqa: F401  (the module-scoped untrained-actor fixture)


def load_script(name: str = "robust_targets"):
    path = Path(__file__).parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_target_is_measured_judged_and_reused_on_a_rerun(checkpoint, tmp_path, capsys):  # noqa: F811
    script, out = load_script(), tmp_path / "targets"
    args = ["--policy", str(checkpoint), "--baseline", str(checkpoint), "--out", str(out), "--trials", "1",
            "--length", "2", "--skip", "mujoco"]
    code = script.main(args)
    table = (out / "targets.md").read_text()
    for target in ("default, mean", "default, sampled", "rough, mean (vs oracle)", "default, >= baseline"):
        assert f"| {target} |" in table, target
    assert "0.90 m rows" in table and "straight, 25 % missing" in table  # the held-out fields
    oracle = json.loads((out / "oracle_default.json").read_text())
    assert len(oracle["successes"]) == 15 and oracle["length"] == 2.0
    assert all(0 <= count <= 1 for count in oracle["successes"].values())  # of one trial each
    assert sum(oracle["successes"].values()) >= 14  # the oracle drives 2 m of nearly every field
    # the same policy as its own baseline cannot be worse than itself
    baseline_rows = [line for line in table.splitlines() if line.startswith("| default, >= baseline |")]
    assert baseline_rows and all(line.endswith("| PASS |") for line in baseline_rows)
    assert code == (1 if "FAIL" in table else 0)
    capsys.readouterr()
    script.main(args)  # every part is reused, none measured again
    assert capsys.readouterr().out.count("reusing") == 5  # the oracle's rough column is its default one


def test_the_diagnosis_bins_validation_by_field_shape_and_probes_steering(checkpoint, capsys):  # noqa: F811
    script = load_script("diagnose_policy")
    assert script.main([str(checkpoint), "--trials", "4", "--frequency", "0", "3", "--amplitude", "0", "0.3"]) == 0
    text = capsys.readouterr().out
    assert "f (0.0, 3.0), A (0.0, 0.3)" in text  # the geometry asked for, not the world's
    assert "by peak curvature (1/m)" in text and "the oracle on the same draws: 4/4" in text
    probes = [line for line in text.splitlines() if line.strip().startswith("heading")]
    assert len(probes) == 8 and all(len(line.split()) == 4 + 9 for line in probes)  # 2 headings x 4 spacings


def test_the_bend_anatomy_reports_paths_crashes_and_a_mirror_averaged_actor(checkpoint, capsys):  # noqa: F811
    script = load_script("bend_anatomy")
    assert script.main([str(checkpoint), "--trials", "3", "--length", "4", "--mirror-average"]) == 0
    text = capsys.readouterr().out
    assert text.count("m per m of row (centre line 1.0645)") == 2  # f 2.6, A 0.2: the plain and the averaged actor
    assert "0.35 m plants" in text and "0.90 m rows" in text
    # the average of an actor and its mirror image is odd: the mirrored input gets the negated action
    policy = script.load_policy(checkpoint)
    averaged = script.MirrorAveraged(policy.actor, (30, 30), last_command=False)
    maps = torch.rand(5, 2700)
    mirrored = mirror_row_maps(maps, (30, 30))
    act = [averaged(TensorDict({"policy": m}, batch_size=[5])) for m in (maps, mirrored)]
    torch.testing.assert_close(act[1], -act[0])
