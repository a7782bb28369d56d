"""Pictures of denoised takes for docs/benchmarks/denoise.md: one PNG per take, the carrying hand's
height and depth over time as raw, a filter, the model and the truth draw them (cv2, written
by viz/charts.py's write_png).

    python -m reach.bench.denoise_plots RUN SESSION TAKE... --out DIR [--mask FIRST-LAST]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from reach.capture.session import Session
from reach.capture.truth import read_truth
from reach.core.skeleton import hand_point
from reach.denoise.api import load_checked_model, run_method
from reach.denoise.observe import observe
from reach.label.store import LabelStore
from reach.viz.charts import write_png

SIZE = (900, 520)
COLOURS = {"raw": (160, 160, 160), "butterworth": (40, 140, 230), "model": (40, 170, 40), "truth": (30, 30, 30)}


def plot_take(path: Path, title: str, times: np.ndarray, tracks: dict[str, np.ndarray], hands: str,
              mask: tuple[int, int] | None = None) -> None:
    """Two panels (the hand's y, then z, metres) of every track in `tracks` over time."""
    import cv2


    w, h = SIZE
    img = np.full((h, w, 3), 255, np.uint8)
    cv2.putText(img, title, (12, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    left, right = 60, w - 20
    panels = [(1, "hand height y (m)", 40, h // 2 - 10), (2, "hand depth z (m)", h // 2 + 20, h - 30)]
    t0, t1 = times[0], times[-1]

    def px(t):
        return int(left + (t - t0) / max(t1 - t0, 1e-9) * (right - left))

    for axis, label, top, bottom in panels:
        values = {k: hand_point(v, hands)[:, axis] for k, v in tracks.items()}
        finite = np.concatenate([v[np.isfinite(v)] for v in values.values()])
        lo, hi = np.percentile(finite, 0.5) - 0.02, np.percentile(finite, 99.5) + 0.02

        def py(v):
            return int(bottom - (v - lo) / max(hi - lo, 1e-9) * (bottom - top))  # noqa: B023 (used within this iteration)

        cv2.rectangle(img, (left, top), (right, bottom), (200, 200, 200), 1)
        cv2.putText(img, label, (left + 4, top + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{hi:.2f}", (6, top + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{lo:.2f}", (6, bottom), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        if mask is not None:
            cv2.rectangle(img, (px(times[mask[0]]), top + 1), (px(times[mask[1]]), bottom - 1), (225, 225, 250), -1)
        for name, v in values.items():
            pts = [(px(t), py(y)) for t, y in zip(times, v) if np.isfinite(y)]
            if len(pts) > 1:
                cv2.polylines(img, [np.array(pts, np.int32)], False, COLOURS.get(name, (0, 0, 200)),
                              2 if name != "raw" else 1, cv2.LINE_AA)
    x = left
    for name in tracks:
        cv2.line(img, (x, h - 10), (x + 20, h - 10), COLOURS.get(name, (0, 0, 200)), 2)
        cv2.putText(img, name, (x + 24, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        x += 130
    write_png(path, img)


def main(argv=None) -> int:
    import argparse


    ap = argparse.ArgumentParser(prog="python -m reach.bench.denoise_plots")
    ap.add_argument("run")
    ap.add_argument("session")
    ap.add_argument("takes", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--mask", default=None, help="FIRST-LAST source frames blanked on purpose")
    args = ap.parse_args(argv)
    mask = tuple(int(v) for v in args.mask.split("-")) if args.mask else None
    model = load_checked_model(args.run)
    session = Session.open(args.session)
    labels = LabelStore(session.root).load()
    obs = [observe(session.read_take(t), labels[t], model.frames, mask=mask) for t in args.takes]
    model_tracks, _, _ = run_method("model", obs, model)
    bw_tracks, _, _ = run_method("butterworth", obs, model)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for o, m, b in zip(obs, model_tracks, bw_tracks):
        tid = o.take.path.stem
        truth = read_truth(session.truth_path(tid)).positions.astype(np.float64)
        raw = np.where(o.valid[..., None], o.raw, np.nan)
        suffix = f"-mask{mask[0]}-{mask[1]}" if mask else ""
        plot_take(
            out / f"take{tid}{suffix}.png",
            f"take {tid} ({o.hands} hand){' masked ' + args.mask if mask else ''}",
            o.times,
            {"raw": raw, "butterworth": b, "model": m, "truth": truth},
            o.hands,
            mask,
        )
        print(out / f"take{tid}{suffix}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
