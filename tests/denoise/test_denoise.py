"""reach denoise: the API and the command on the simulated fixture session, with a tiny model
made for the test (its fits are poor: these tests check the mechanics, docs/benchmarks/denoise.md
the figures)."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest
from cli_helpers import reach, reach_json

from reach.capture.session import Session
from reach.core.outcome import Outcome
from reach.core.skeleton import INFERRED
from reach.denoise.api import denoise
from reach.denoise.fit import FitParams
from reach.label.store import LabelStore

QUICK = FitParams(steps=3, candidates=2)
QUICK_PARAMS = ["--param", "steps=3", "--param", "candidates=2"]
METHOD_KEYS = {"error_mean_cm", "error_p95_cm", "error_mean_cm_by_group", "gross_error_fraction",
               "jitter", "gap_error_median_cm"}


@pytest.fixture
def session(tmp_path, labelled):
    s = tmp_path / "lab1"
    shutil.copytree(labelled, s)
    return s


def digest(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.name.endswith(".lock")}


def test_filter_api_writes_a_new_session_with_source_ids_labels_and_provenance(session, tmp_path, tiny_run):
    before = digest(session)
    out = tmp_path / "clean"
    result = denoise(tiny_run, session, out=out, method="butterworth")
    assert digest(session) == before  # the input is never rewritten
    assert result.outcome is Outcome.PARTIAL  # 0007 has no label: skipped, the rest written
    assert [s["take"] for s in result.skipped] == ["0007"]
    assert "label" in result.skipped[0]["reason"]
    assert result.written == ["0001", "0002", "0003", "0004", "0005", "0006"]
    src_labels, out_labels = LabelStore(session).load(), LabelStore(out).load()
    assert sorted(out_labels) == result.written
    src = Session.open(session)
    for tid in result.written:
        take = Session.open(out).read_take(tid)
        source = src.read_take(tid)
        assert take.n_frames == source.n_frames
        np.testing.assert_array_equal(take.timestamps, source.timestamps)
        prov = take.metadata["denoise"]
        assert prov["source"]["take"] == tid and prov["source"]["session"] == "lab1"
        assert (
            prov["source"]["sha256"] == hashlib.sha256((session / "takes" / f"{tid}.arrows").read_bytes()).hexdigest()
        )
        assert prov["method"] == "butterworth" and prov["parameters"]["cutoff_hz"] == 6.0
        joints = take.joints.reshape(-1, 25, 3)
        assert np.isfinite(joints).all() and len(joints) == take.n_frames  # every frame, every joint
        lab, orig = out_labels[tid], src_labels[tid]
        assert (lab.pick_frame, lab.place_frame, lab.segment, lab.hands) == \
               (orig.pick_frame, orig.place_frame, orig.segment, orig.hands)
        assert "derived" in lab.notes and lab.labelled_by == "reach denoise"
    assert not (out / "takes" / "0007.arrows").exists()


def test_model_api_records_the_model_hash_and_fit_residual(session, tmp_path, tiny_run):
    out = tmp_path / "model"
    result = denoise(tiny_run, session, out=out, takes=["1", "0002"], fit_params=QUICK)
    assert result.outcome is Outcome.COMPLETE and result.written == ["0001", "0002"]
    model_hash = hashlib.sha256((tiny_run / "model.pt").read_bytes()).hexdigest()
    for tid in result.written:
        prov = Session.open(out).read_take(tid).metadata["denoise"]
        assert prov["model"]["sha256"] == model_hash
        assert prov["method"] == "model" and prov["parameters"]["fit"]["steps"] == 3
        assert prov["fit"]["residual_cm"] >= 0 and np.isfinite(prov["fit"]["residual_cm"])
        assert isinstance(prov["goal_out_of_range"], list)


def test_denoised_session_is_read_by_info_label_and_build_dataset(session, tmp_path, tiny_run):
    out = tmp_path / "S2"
    proc = reach("denoise", tiny_run, session, "--out", out, "--method", "savgol", check=False)
    assert proc.returncode == 3, proc.stderr
    info = reach_json("info", out, "--json")
    takes = info["takes"] if isinstance(info, dict) else info
    assert len(takes) == 6
    listed = reach_json("label", "list", out, "--json")
    assert len(listed if isinstance(listed, list) else listed["labels"]) == 6
    proc = reach("build-dataset", out, "--out", tmp_path / "D", check=False)
    assert proc.returncode == 0, proc.stderr


def test_mask_blanks_frames_which_are_filled_and_marked_inferred(session, tmp_path, tiny_run):
    out = tmp_path / "masked"
    result = denoise(tiny_run, session, out=out, takes=["0001"], method="butterworth", mask=(40, 49))
    assert result.written == ["0001"]
    take = Session.open(out).read_take("0001")
    states = take.states.reshape(-1, 25)
    assert (states[40:50] == INFERRED).all()
    with np.load(session / "takes" / "0001.truth.npz") as z:
        truth = z["positions"]
    joints = take.joints.reshape(-1, 25, 3)
    # Ten frames (a third of a second) bridged by interpolation: a fast hand strays from
    # the straight line, but on average the fill is within a few centimetres of the truth.
    assert np.linalg.norm(joints[40:50] - truth[40:50], axis=-1).mean() < 0.06


def test_check_truth_json_has_every_method_and_key(session, tiny_run):
    proc = reach("denoise", tiny_run, session, "--check-truth", "--json", *QUICK_PARAMS, check=False)
    assert proc.returncode == 3, proc.stderr
    summary = json.loads(proc.stdout)  # --json alone on stdout
    assert set(summary["methods"]) >= {"raw", "holt", "butterworth", "savgol", "model"}
    for name, m in summary["methods"].items():
        assert METHOD_KEYS <= set(m), name
        assert set(m["error_mean_cm_by_group"]) == {"spine_head", "arms", "hands", "legs", "feet"}
        assert m["error_p95_cm"] >= m["error_mean_cm"] * 0.5
    for name in ("holt", "butterworth", "savgol", "model"):
        assert set(summary["methods"][name]["gap_error_median_cm"]) == {"5", "10", "20"}
    assert summary["takes"] == 6
    # The zero-lag low-pass removes the simulated white jitter: less of it than raw.
    assert summary["methods"]["butterworth"]["jitter"]["mm"] < summary["methods"]["raw"]["jitter"]["mm"]


def test_out_equal_to_or_inside_the_input_is_refused(session, tiny_run):
    for out in (session, session / "inner"):
        proc = reach("denoise", tiny_run, session, "--out", out, "--method", "holt", check=False)
        assert proc.returncode == 1
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "--out" in lines[0], proc.stderr
    assert not (session / "inner").exists()


def test_damaged_take_is_skipped_and_the_rest_goes_on(session, tmp_path, tiny_run):
    path = session / "takes" / "0003.arrows"
    path.write_bytes(path.read_bytes()[:200])  # cut inside the first batch, its sidecar now wrong
    out = tmp_path / "out"
    proc = reach("denoise", tiny_run, session, "--out", out, "--method", "holt", "--json", check=False)
    assert proc.returncode == 3
    summary = json.loads(proc.stdout)
    skipped = {s["take"]: s["reason"] for s in summary["skipped"]}
    assert set(skipped) == {"0003", "0007"} and "damaged" in skipped["0003"]
    assert summary["written"] == ["0001", "0002", "0004", "0005", "0006"]
    assert not any((out / "takes").glob("0003.*"))


def test_a_goal_far_outside_the_training_range_warns_and_is_recorded(session, tmp_path, tiny_run, caplog):
    store = LabelStore(session)
    from dataclasses import replace
    label = store.get("0002")
    store.apply([replace(label, pick=(label.pick[0] + 3.0, label.pick[1], label.pick[2]))], "set", "test")
    out = tmp_path / "far"
    result = denoise(tiny_run, session, out=out, takes=["0002"], fit_params=QUICK)
    assert result.written == ["0002"]
    prov = Session.open(out).read_take("0002").metadata["denoise"]
    assert any(w.startswith("pick x") for w in prov["goal_out_of_range"])
    warnings = [r.getMessage() for r in caplog.records if r.name == "reach.denoise.api" and r.levelname == "WARNING"]
    assert any("0002" in w and "pick x" in w for w in warnings)


def test_a_model_of_another_skeleton_is_refused_in_one_line(session, tmp_path, tiny_run):
    import torch
    payload = torch.load(tiny_run / "model.pt", weights_only=True)
    payload["skeleton"]["joint_names"] = list(payload["skeleton"]["joint_names"])[:20]
    payload["skeleton"]["parents"] = list(payload["skeleton"]["parents"])[:20]
    bad = tmp_path / "other.pt"
    torch.save(payload, bad)
    proc = reach("denoise", bad, session, "--out", tmp_path / "o", check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "another skeleton" in lines[0], proc.stderr
    assert not (tmp_path / "o" / "takes").exists() or not any((tmp_path / "o" / "takes").iterdir())


def test_a_missing_run_and_bad_options_are_one_line_errors(session, tmp_path):
    proc = reach("denoise", tmp_path / "nowhere", session, "--out", tmp_path / "o", check=False)
    assert proc.returncode == 1 and "no model file" in proc.stderr
    proc = reach("denoise", tmp_path / "nowhere", session, "--method", "holt", check=False)
    assert proc.returncode == 1 and "--out is required" in proc.stderr
    proc = reach("denoise", tmp_path / "nowhere", session, "--out", tmp_path / "o", "--method", "savgol",
                 "--param", "window=4", check=False)
    assert proc.returncode == 1 and "window" in proc.stderr
    proc = reach("denoise", tmp_path / "nowhere", session, "--out", tmp_path / "o", "--param", "alpha=1",
                 check=False)
    assert proc.returncode == 1 and "model has no parameter alpha" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def _observed(labelled, tid="0001"):
    from reach.capture.truth import read_truth
    from reach.denoise.observe import observe
    src = Session.open(labelled)
    obs = observe(src.read_take(tid), LabelStore(labelled).load()[tid], 32)
    return obs, read_truth(src.truth_path(tid)).positions.astype(np.float64)


def test_a_flipped_limb_is_replaced_where_the_fit_knows_the_motion(labelled):
    from reach.core.skeleton import JOINT
    from reach.denoise.inpaint import assemble
    obs, truth = _observed(labelled)
    rows = obs.segment.rows
    first = (rows.start + rows.stop) // 2
    glitch, elbow = slice(first, first + 3), JOINT["ElbowLeft"]
    obs.raw[glitch, elbow] = truth[glitch, elbow] + np.array([0.0, 0.25, 0.0])  # 25 cm up for 3 frames
    obs.valid[glitch, elbow] = True
    out, filled = assemble(obs, truth[rows])  # a fit that is the truth: it explains every move
    assert filled[glitch, elbow].all()
    assert np.linalg.norm(out[glitch, elbow] - truth[glitch, elbow], axis=-1).max() < 0.03
    raw_error = np.linalg.norm(obs.raw - truth, axis=-1)
    assert not (filled & obs.valid & (raw_error < 0.05)).any()  # no good sample is replaced


def test_a_poor_fit_replaces_no_good_observation(labelled):
    from reach.denoise.inpaint import assemble
    obs, truth = _observed(labelled, "0002")
    rows = obs.segment.rows
    t = obs.times[rows][:, None, None]
    poor = truth[rows] + 0.3 * np.sin(2 * np.pi * 3 * t) * np.array([1.0, 0.0, 0.0])  # 30 cm off, at 3 Hz
    out, filled = assemble(obs, poor)
    raw_error = np.linalg.norm(obs.raw - truth, axis=-1)
    assert not (filled & obs.valid & (raw_error < 0.05)).any()
    # The observation keeps the say: the result is near the truth, not near the poor fit.
    good = obs.valid & (raw_error < 0.05)
    assert np.linalg.norm(out - truth, axis=-1)[good].mean() < 0.02


def test_check_truth_skips_a_garbage_or_nan_truth_file_by_name(session, tiny_run):
    """Issue 23: a damaged truth file is named and left out, never read as nulls with exit 0."""
    (session / "takes" / "0001.truth.npz").write_bytes(b"not a zip file")
    good = dict(np.load(session / "takes" / "0002.truth.npz"))
    good["positions"] = good["positions"].copy()
    good["positions"][3, 4, 1] = np.nan
    np.savez(session / "takes" / "0002.truth.npz", **good)
    proc = reach("denoise", tiny_run, session, "--check-truth", "--json", *QUICK_PARAMS, check=False)
    summary = json.loads(proc.stdout)
    assert summary["takes"] == 4  # 6 takes with truth, two of them damaged
    for name in ("0001.truth.npz", "0002.truth.npz"):
        [line] = [x for x in proc.stderr.splitlines() if name in x]
        assert line.startswith("warning: ") and "left out of --check-truth" in line
    assert all(np.isfinite(m["error_mean_cm"]) for m in summary["methods"].values())
