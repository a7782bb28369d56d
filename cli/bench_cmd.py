"""`reach bench`: the speed and memory figures, each measured in this run (reach.bench)."""

from __future__ import annotations

import tempfile
import time

import click

from reach.bench import DEFAULT_SECTIONS, SECTIONS, TARGETS, meets_target, run_section
from reach.core.fileio import to_json


def _verdict(key: str, value: float) -> str:
    met = meets_target(key, value)
    if met is None:
        return ""
    op, target, _ = TARGETS[key]
    return f"target {op} {target:g}: {'met' if met else 'MISSED'}"


def _shown(key: str, value) -> str:
    if isinstance(value, float):
        return f"{value:.1%}" if key.endswith(("_ratio", "_fraction")) else f"{value:,.4g}"
    return str(value)


@click.command()
@click.option("--only", "only", multiple=True, type=click.Choice(list(SECTIONS)),
              help="Run only these sections (repeatable).")
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="Torch threads for the model section (default: torch's own choice).")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON alone on stdout.")
def bench(only, threads, as_json):
    """Measure recorder cost, replay and simulation speed, NTU import, dataset build time and
    memory, and the model's training and sampling throughput against this machine's fp32
    matmul rate. `--only studio` measures the studio in a headless Chromium (opening a
    300-frame take, 30 fps playback, server memory with 600 takes); it is not in the default
    run, which needs no browser.

    FLOPs are counted as 3 x the forward FLOPs torch.utils.flop_counter reports for every
    network pass of an iteration (the gradient penalty's pass counted like the others).
    Figures vary with machine load: compare ratios from one run.
    """
    figures: dict = {}
    details: dict = {}
    with tempfile.TemporaryDirectory(prefix="reach-bench-") as tmp:
        for name in only or DEFAULT_SECTIONS:
            click.echo(f"[{name}] measuring...", err=True)
            t0 = time.perf_counter()
            options = {"threads": threads} if name == "model" else {}
            result = run_section(name, tmp, **options)
            figures.update({k: v for k, v in result.items() if k in TARGETS})
            details[name] = {k: v for k, v in result.items() if k not in TARGETS}
            click.echo(f"[{name}] {time.perf_counter() - t0:.1f} s", err=True)
    if as_json:
        click.echo(to_json({**figures, "details": details}, indent=2, what="bench figures"))
        return
    click.echo(f"{'figure':<24}{'value':>14}  unit        verdict")
    for key in TARGETS:
        if key in figures:
            click.echo(f"{key:<24}{_shown(key, figures[key]):>14}  {TARGETS[key][2]:<11} "
                       f"{_verdict(key, figures[key])}")
    for name, section in details.items():
        click.echo(f"\n[{name}] details")
        for key, value in section.items():
            click.echo(f"  {key:<32}{_shown(key, value)}")
