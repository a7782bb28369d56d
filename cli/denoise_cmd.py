"""`reach denoise`: clean and in-paint takes by the trained model or a filter, into a new session."""

from __future__ import annotations

import click

from reach.cli.exits import exit_code
from reach.cli.progress import StderrProgress, collect_warnings
from reach.core.errors import ReachError
from reach.core.fileio import to_json
from reach.denoise.api import denoise as run_denoise


def _frames(text):
    """--mask FIRST-LAST (or one frame) -> (first, last)."""
    if text is None:
        return None
    try:
        a, _, b = text.partition("-")
        first, last = int(a), int(b or a)
    except ValueError:
        raise click.BadParameter(f"expected FIRST-LAST source frames, e.g. 40-49; got {text!r}") from None
    if first < 0 or last < first:
        raise click.BadParameter(f"expected 0 <= FIRST <= LAST, got {text!r}")
    return first, last


def _param(values):
    out = {}
    for v in values:
        key, eq, num = v.partition("=")
        if not eq:
            raise click.BadParameter(f"expected NAME=VALUE, got {v!r}")
        try:
            out[key.strip()] = int(num) if num.strip().lstrip("-").isdigit() else float(num)
        except ValueError:
            raise click.BadParameter(f"{key}: expected a number, got {num!r}") from None
    return out


@click.command("denoise")
@click.argument("run", type=click.Path())
@click.argument("session", type=click.Path(file_okay=False))
@click.argument("takes", nargs=-1)
@click.option("--out", type=click.Path(file_okay=False),
              help="New session for the denoised takes (outside the input). Required unless --check-truth.")
@click.option("--method", type=click.Choice(["model", "holt", "butterworth", "savgol"]), default="model",
              show_default=True, help="model: fit the trained model to each take; the filters: the Kinect "
              "SDK's double-exponential smoothing, a 4th-order zero-lag 6 Hz Butterworth, Savitzky-Golay.")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="A method parameter (repeatable), e.g. cutoff_hz=5 (butterworth), smoothing=0.7 "
                   "(holt), window=11 (savgol), steps=200 (model).")
@click.option("--mask", "mask", metavar="FIRST-LAST", help="Blank these source frames on purpose "
              "(testing in-painting).")
@click.option("--check-truth", is_flag=True, help="Simulated takes only: measure raw, every filter and "
              "the model against the noise-free truth (never used in fitting).")
@click.option("--threads", default=1, show_default=True, type=click.IntRange(1),
              help="Torch threads for the model fit. One by default: on 2 shared, busy cores a "
                   "second thread made the fit 8x slower (measured: 1.1 s vs 8.9 s per take).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary alone on stdout.")
@click.pass_context
def denoise(ctx, run, session, takes, out, method, params, mask, check_truth, threads, as_json):
    """Denoise and in-paint the labelled takes of SESSION (or only TAKES) with the model of RUN
    (a run folder or its model.pt) or a filter, into the new session --out.

    Each denoised take keeps its source's id, label (copied, marked derived) and provenance.
    Exit 0 when every take was denoised, 3 when some were skipped (listed on stderr), 1 when
    none was.
    """

    if out is None and not check_truth:
        raise ReachError("--out is required (a new session for the denoised takes), unless --check-truth")
    if method == "model" or check_truth:
        import torch
        torch.set_num_threads(threads)
    with StderrProgress() as bar, collect_warnings() as warnings:
        result = run_denoise(run, session, out=out, takes=takes, method=method, params=_param(params),
                             mask=_frames(mask), check_truth=check_truth, progress=bar)
    code = exit_code(result.outcome)
    summary = {"out": out, "method": method, "exit_code": code, "written": result.written,
               "skipped": result.skipped}
    if result.truth is not None:
        summary.update(result.truth)
    if as_json:
        summary["warnings"] = warnings
        click.echo(to_json(summary, indent=2, what="denoise --json summary"))
    else:
        if out is not None:
            click.echo(f"wrote {out}: {len(result.written)} takes denoised ({method}), "
                       f"{len(result.skipped)} skipped")
        if result.truth is not None:
            click.echo(_truth_table(result.truth))
    ctx.exit(code)


def _truth_table(truth: dict) -> str:
    rows = [f"against truth, {truth['takes']} takes (error cm; gross = frames with a joint > 10 cm off)",
            f"{'method':<12}{'mean':>7}{'p95':>7}{'hands':>7}{'arms':>7}{'gross':>8}{'jitter mm':>10}"
            f"{'gap5':>7}{'gap10':>7}{'gap20':>7}"]
    for name, m in truth["methods"].items():
        g = m["gap_error_median_cm"]

        def f(v, w=7):
            return f"{'-':>{w}}" if v is None else f"{v:>{w}.2f}"

        rows.append(f"{name:<12}{f(m['error_mean_cm'])}{f(m['error_p95_cm'])}"
                    f"{f(m['error_mean_cm_by_group']['hands'])}{f(m['error_mean_cm_by_group']['arms'])}"
                    f"{f(m['gross_error_fraction'], 8)}{f(m['jitter']['mm'], 10)}"
                    f"{f(g['5'])}{f(g['10'])}{f(g['20'])}")
    fl = truth["model_floor"]
    rows.append(f"model floor (fit to the noise-free truth): mean {fl['fit_to_truth_error_mean_cm']:.2f} cm, "
                f"p95 {fl['fit_to_truth_error_p95_cm']:.2f} cm")
    return "\n".join(rows)
