"""`reach demo`: the whole path end to end, small, through the command line."""

import json

from cli_helpers import reach


def test_demo_runs_every_stage_and_resumes(tmp_path):
    out = tmp_path / "demo"
    proc = reach("demo", "--takes", 40, "--minutes", 0.1, "--out", out, "--json", subprocess_run=True)
    summary = json.loads(proc.stdout)  # the summary alone on stdout
    assert set(summary["stages"]) == {"capture", "label", "dataset", "train", "evaluate"}
    assert summary["stages"]["capture"]["recorded_now"] == 40
    assert summary["stages"]["label"]["truth_check"]["median_goal_error_cm"] <= 3
    assert summary["stages"]["dataset"]["used"] == 40
    assert (out / "run" / "model.pt").exists() and (out / "dataset" / "manifest.json").exists()
    report = json.loads((out / "evaluation" / "report.json").read_text())
    for key in ("goal_error_cm", "success_10cm", "bone_length_error", "foot_skating_ratio", "jitter",
                "apd", "frechet", "precision", "recall", "data"):
        assert key in report
    assert "simulated" in json.dumps(report["data"])
    assert summary["headline"]["success_both_10cm"] == report["success_10cm"]["both"]
    assert len(summary["samples"]) == 6 and all((out / "samples" / name).exists()
                                                for name in ("pair1.png", "pair3.gif"))
    assert "goal success at 10 cm" in proc.stderr
    # The distribution line quotes what the verdict compares with: fresh takes at the same goals.
    h = summary["headline"]
    assert h["frechet_fresh"] == report["frechet"]["floor_matched"] and h["apd_fresh"] == report["fresh"]["apd"]
    assert f"(fresh takes at the same goals {h['frechet_fresh']:.3g})" in proc.stderr
    # A second run finds every stage done and only re-measures.
    again = json.loads(reach("demo", "--takes", 40, "--out", out, "--json").stdout)
    assert again["stages"]["capture"]["recorded_now"] == 0
    assert "train" not in again["stages"] and "dataset" not in again["stages"]
    assert again["headline"] == summary["headline"]  # evaluation is deterministic
