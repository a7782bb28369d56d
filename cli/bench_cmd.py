"""`reach bench`: the speed and memory figures, each measured in this run."""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
import time

import click

SECTIONS = ("capture", "import", "build", "model")
TARGETS = {
    "recorder_ms_per_frame": ("<=", 0.03, "ms"),
    "replay_frames_per_s": (">=", 30_000, "frames/s"),
    "ntu_import_mb_per_s": (">=", 65, "MB/s"),
    "build_600_s": ("<=", 10, "s"),
    "build_600_peak_mb": ("<", 1000, "MB"),
    "matmul_gflops": (None, None, "GFLOP/s"),
    "train_gflops": (None, None, "GFLOP/s"),
    "train_ratio": (">=", 0.70, "of matmul"),
    "sample_motions_per_s": (None, None, "motions/s"),
    "sample_ratio": (">=", 0.85, "of matmul"),
}


def _run_section(name: str, tmp: str) -> dict:
    if name == "capture":
        from ..capture.bench import bench_capture
        return bench_capture(workdir=tmp)
    if name == "import":
        from ..capture.importer import bench_ntu_import
        return bench_ntu_import(tmp, log=None)
    if name == "build":
        from ..dataset.build import bench_build
        return bench_build(tmp)
    if name == "model":
        from ..model.flops import benchmark
        return benchmark(out=sys.stderr)
    raise ValueError(name)


def _verdict(key, value):
    op, target, _ = TARGETS[key]
    if op is None:
        return ""
    ok = {"<=": value <= target, ">=": value >= target, "<": value < target}[op]
    return f"target {op} {target:g}: {'met' if ok else 'MISSED'}"


@click.command()
@click.option("--only", "only", multiple=True, type=click.Choice(SECTIONS),
              help="Run only these sections (repeatable).")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON alone on stdout.")
def bench(only, as_json):
    """Measure recorder cost, replay speed, NTU import, dataset build time and memory, and the
    model's training and sampling throughput against this machine's fp32 matmul rate.

    FLOPs are counted as 3 x the forward FLOPs torch.utils.flop_counter reports for every
    network pass of an iteration (the gradient penalty's pass counted like the others).
    Figures vary with machine load: compare ratios from one run.
    """
    figures: dict = {}
    sections = only or SECTIONS
    with tempfile.TemporaryDirectory(prefix="reach-bench-") as tmp:
        for name in sections:
            click.echo(f"[{name}] measuring...", err=True)
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(sys.stderr):
                result = _run_section(name, tmp)
            figures.update({k: v for k, v in result.items() if k in TARGETS})
            figures.setdefault("details", {})[name] = {k: v for k, v in result.items() if k not in TARGETS}
            click.echo(f"[{name}] {time.perf_counter() - t0:.1f} s", err=True)
    if as_json:
        click.echo(json.dumps(figures, indent=2, default=float))
        return
    click.echo(f"{'figure':<24}{'value':>14}  unit        verdict")
    for key in TARGETS:
        if key in figures:
            v = figures[key]
            shown = f"{v:.1%}" if key.endswith("_ratio") else f"{v:,.4g}"
            click.echo(f"{key:<24}{shown:>14}  {TARGETS[key][2]:<11} {_verdict(key, v)}")
