"""Benchmarks: each section measures on this machine, now, and returns its figures as a dict.

Nothing here prints or runs the command line; `reach bench` (cli/bench_cmd.py) shows the
figures. The sections are imported only when run, so that measuring capture never imports
torch. TARGETS is the one table of what each headline figure should reach; a figure missing
from it is a detail (reported, never judged). Figures vary with machine load and are never
asserted in tests.
"""

from __future__ import annotations

import importlib

# section -> (module, function). Each function takes a scratch folder (which it may fill and
# leaves for the caller to remove) and returns a flat dict of figures.
SECTIONS = {
    "capture": ("reach.bench.capture", "bench_capture_section"),
    "import": ("reach.bench.ntu", "bench_ntu_import"),
    "build": ("reach.bench.build", "bench_build"),
    "model": ("reach.bench.model", "bench_model"),
    "studio": ("reach.bench.studio", "bench_studio"),
}
# What `reach bench` runs without --only: the studio's figures need a browser, the rest not.
DEFAULT_SECTIONS = ("capture", "import", "build", "model")

# figure -> (comparison, target, unit). A comparison of None: shown, not judged.
TARGETS = {
    "recorder_ms_per_frame": ("<=", 0.03, "ms"),
    "replay_frames_per_s": (">=", 30_000, "frames/s"),
    "recorder_colour_ms_per_frame": ("<=", 0.03, "ms"),
    "colour_delivered_per_s": (None, None, "frames/s"),
    "colour_written_per_s": (None, None, "frames/s"),
    "colour_written_fraction": (">=", 0.99, "of delivered"),
    "ntu_import_mb_per_s": (">=", 65, "MB/s"),
    "build_600_s": ("<=", 10, "s"),
    "build_600_peak_mb": ("<", 1000, "MB"),
    "matmul_gflops": (None, None, "GFLOP/s"),
    "train_gflops": (None, None, "GFLOP/s"),
    "train_ratio": (">=", 0.70, "of matmul"),
    "sample_motions_per_s": (None, None, "motions/s"),
    "sample_ratio": (">=", 0.85, "of matmul"),
    "studio_open_ms": ("<=", 300, "ms"),
    "studio_late_fraction": ("<=", 0.01, "of frames"),
    "studio_server_mb": (None, None, "MB"),
}


def meets_target(figure: str, value: float) -> bool | None:
    """Whether `value` meets the figure's target; None where the figure has none."""
    op, target, _ = TARGETS[figure]
    if op is None:
        return None
    return {"<=": value <= target, ">=": value >= target, "<": value < target}[op]


def run_section(name: str, workdir, **options) -> dict:
    """Run one section (a key of SECTIONS) with `workdir` as its scratch folder; `options`
    go to its function (the model section takes `threads`)."""
    if name not in SECTIONS:
        raise ValueError(f"unknown benchmark section {name!r}: use one of {', '.join(SECTIONS)}")
    module, function = SECTIONS[name]
    return getattr(importlib.import_module(module), function)(workdir, **options)
