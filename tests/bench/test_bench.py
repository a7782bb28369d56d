"""The benchmark package: each section runs on small inputs and returns consistent figures.

Speeds are never asserted (they vary with machine load); what is checked is that each figure
is what its name says: counts match the work done, rates are work over time, and the peak
memory is the measured process's own.
"""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import reach_json

from reach import bench
from reach.bench import build as bench_build_module
from reach.bench import ntu_baseline
from reach.bench.capture import bench_capture, bench_sim
from reach.bench.ntu import bench_ntu_import, synthetic_ntu_recording, write_synthetic_ntu_files
from reach.capture import ntu
from reach.capture.ntu import NtuRecording
from reach.capture.plausibility import outside_view
from reach.capture.session import Session
from reach.capture.takefile import read_take

REPO = Path(__file__).resolve().parents[2]
NTU_FIXTURE = REPO / "fixtures" / "ntu" / "S099C001P001R001A006.skeleton"


def test_targets_are_judged_in_their_direction():
    # Written out from the stated targets, not read back from the table.
    assert bench.meets_target("recorder_ms_per_frame", 0.03) is True
    assert bench.meets_target("recorder_ms_per_frame", 0.031) is False
    assert bench.meets_target("ntu_import_mb_per_s", 64.9) is False
    assert bench.meets_target("build_600_peak_mb", 1000) is False
    assert bench.meets_target("train_ratio", 0.70) is True
    assert bench.meets_target("matmul_gflops", 1.0) is None
    with pytest.raises(ValueError, match="unknown benchmark section"):
        bench.run_section("nonsense", ".")


def test_bench_capture_counts_the_frames_it_records(tmp_path):
    out = bench_capture(frames=200, workdir=tmp_path)
    assert out["frames"] == 200
    assert out["recorder_ms_per_frame"] > 0 and out["replay_frames_per_s"] > 0
    assert list(tmp_path.iterdir()) == []  # its scratch session is removed again


def test_bench_sim_reports_its_figures():
    result = bench_sim(n_takes=3)
    assert result["sim_takes"] == 3
    assert 0 < result["sim_median_ms"] <= result["sim_max_ms"]
    assert 60 <= result["sim_frames_per_take"] <= 200


def test_baseline_reader_reads_what_the_importer_reads():
    out = ntu_baseline.read_skeleton(NTU_FIXTURE)
    rec = ntu.read_ntu_skeleton(NTU_FIXTURE)
    slot = np.concatenate([[0], (np.diff(rec.body_frame) == 0).astype(int)])
    for k in range(2):
        rows = np.flatnonzero(slot == k)
        np.testing.assert_allclose(out[f"skel_body{k}"][rec.body_frame[rows]], rec.joints[rows],
                                   rtol=1e-6)
    assert out["n_bodies"] == [1, 1, 2, 2, 2, 2, 2]


def test_synthetic_ntu_recording_is_plausible():
    rec, _ = synthetic_ntu_recording(np.random.default_rng(0), 90, 2)
    assert rec.n_frames == 90 and len(rec.distinct_body_ids()) == 2
    assert not outside_view(rec.joints).any()
    assert isinstance(rec, NtuRecording)


def test_bench_ntu_import_imports_every_file(tmp_path):
    out = bench_ntu_import(tmp_path, n_files=4, repeats=1)
    files = sorted((tmp_path / "ntu").glob("*.skeleton"))
    assert out["files"] == 4 == len(files)
    assert out["mb"] == round(sum(p.stat().st_size for p in files) / 1e6, 1)
    # The rate is the exact size over the exact time; the figures shown are rounded (MB to 0.1,
    # seconds to 0.001), so the rate must lie within what those roundings allow, no more.
    exact_mb = sum(p.stat().st_size for p in files) / 1e6
    seconds = out["seconds"]
    slowest, fastest = exact_mb / (seconds + 0.0005), exact_mb / max(seconds - 0.0005, 1e-9)
    assert slowest - 0.05 <= out["ntu_import_mb_per_s"] <= fastest + 0.05
    assert out["baseline_mb_per_s"] > 0 and out["speedup"] > 0
    session = Session.open(tmp_path / "session-0")
    assert len(session.entries()) == 4
    # The takes hold the files' frames: the import timed was a real one.
    frames = sorted(read_take(p).n_frames for p in session.take_paths())
    assert frames == sorted(ntu.read_ntu_skeleton(p).n_frames for p in files)


def test_synthetic_files_have_ntu_names_of_a_setup_that_does_not_exist(tmp_path):
    paths = write_synthetic_ntu_files(tmp_path, n_files=3, seed=1)
    assert [p.name for p in paths] == ["S099C001P001R001A006.skeleton", "S099C002P001R001A006.skeleton",
                                       "S099C003P001R001A006.skeleton"]


def test_bench_build_builds_the_dataset_it_times(tmp_path):
    out = bench_build_module.bench_build(tmp_path, n_takes=3)
    assert out["takes"] == 3 and 0 < out["takes_used"] <= 3
    assert out["build_600_s"] > 0 and out["build_600_peak_mb"] > 0
    assert (tmp_path / "bench_dataset" / "manifest.json").is_file()
    if Path("/proc/self/status").exists():
        assert out["peak_memory_method"].startswith("VmHWM")


def _hold_and_measure(mb: int) -> float:
    block = np.ones(mb * 2**20 // 8)  # written, so resident
    peak = bench_build_module.peak_rss_mb()[0]
    del block
    return peak


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="VmHWM is Linux's")
def test_peak_memory_is_the_measured_process_own():
    # A child spawned by a process holding 300 MB reports its own peak, not the parent's
    # (ru_maxrss would report at least 300 MB here); a child that holds 200 MB reports them.
    held = np.ones(300 * 2**20 // 8)
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        small = pool.submit(bench_build_module.peak_rss_mb).result()[0]
        large = pool.submit(_hold_and_measure, 200).result()
    assert held[-1] == 1.0
    assert small < 150
    assert large >= 200


def test_reach_bench_capture_json():
    figures = reach_json("bench", "--only", "capture", "--json", subprocess_run=True)
    assert set(figures) == {"recorder_ms_per_frame", "replay_frames_per_s", "recorder_colour_ms_per_frame",
                            "colour_delivered_per_s", "colour_written_per_s", "colour_written_fraction",
                            "details"}
    assert figures["details"]["capture"]["frames"] == 30_000
    assert figures["details"]["capture"]["sim_takes"] == 20


def test_capture_bench_does_not_import_torch():
    code = ("import sys, tempfile; from reach.bench import run_section\n"
            "from reach.bench.capture import bench_capture\n"
            "with tempfile.TemporaryDirectory() as t: bench_capture(100, t)\n"
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
