"""What each part of the model method contributes (docs/benchmarks/denoise.md): on one session, the
model fitted once, then the method's assembly with and without its parts, against the truth.

    python -m reach.bench.denoise_ablation RUN SESSION [--json]

Rows: butterworth (the filter alone); butterworth + rigid bones (the take's bone lengths imposed
on the filtered track: the body prior without the learned model); the model method without the
rigid bones; the model method as `reach denoise` runs it.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from reach.capture.session import Session
from reach.capture.truth import read_truth
from reach.denoise import filters
from reach.denoise.api import load_checked_model
from reach.denoise.fit import FitParams, fit
from reach.denoise.inpaint import AssembleParams, assemble, rigid
from reach.denoise.observe import observe
from reach.denoise.truth import Tally
from reach.label.store import LabelStore


def ablation(run, session) -> dict:
    import torch  # torch: only once a model is opened

    torch.set_num_threads(1)
    model = load_checked_model(run)
    src = Session.open(session)
    labels = LabelStore(src.root).load()
    obs = [observe(src.read_take(p.stem), labels[p.stem], model.frames)
           for p in src.take_paths() if p.stem in labels and labels[p.stem].usable]
    truths = [read_truth(src.truth_path(o.take.path.stem)).positions.astype(np.float64) for o in obs]
    fits = fit(model, obs, FitParams())
    rows = {"butterworth": [], "butterworth + rigid bones": [], "model method without rigid bones": [],
            "model method": []}
    for o, f in zip(obs, fits, strict=True):
        bw = filters.apply("butterworth", o.raw, o.valid, o.times)
        rows["butterworth"].append(bw)
        rows["butterworth + rigid bones"].append(rigid(bw, o.lengths))
        without_rigid = assemble(o, f.positions, params=AssembleParams(rigid_passes=0))[0]
        rows["model method without rigid bones"].append(without_rigid)
        rows["model method"].append(assemble(o, f.positions)[0])
    out = {}
    for name, tracks in rows.items():
        tally = Tally()
        for o, tr, truth in zip(obs, tracks, truths, strict=True):
            tally.add(tr, truth, o.valid, o.present)
        fig = tally.figures()
        out[name] = {"error_mean_cm": fig["error_mean_cm"], "hands_cm": fig["error_mean_cm_by_group"]["hands"],
                     "arms_cm": fig["error_mean_cm_by_group"]["arms"], "gross_frames": tally.gross,
                     "gross_error_fraction": fig["gross_error_fraction"], "bone_length_cv": fig["bone_length_cv"]}
    raw = Tally()
    for o, truth in zip(obs, truths, strict=True):
        raw.add(o.raw, truth, o.valid, o.present)
    rf = raw.figures()
    return {"session": str(src.root), "takes": len(obs), "frames": raw.frames,
            "raw": {"error_mean_cm": rf["error_mean_cm"], "gross_frames": raw.gross},
            "rows": out}


def main(argv: list[str]) -> int:
    args = [a for a in argv if a != "--json"]
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    figures = ablation(*args)
    if "--json" in argv:
        print(json.dumps(figures, indent=2))
    else:
        raw = figures["raw"]
        print(f"{figures['takes']} takes; raw {raw['error_mean_cm']} cm, {raw['gross_frames']} gross frames")
        for name, r in figures["rows"].items():
            print(f"{name:<34}{r['error_mean_cm']:>7.3f} cm  hands {r['hands_cm']:.3f}  arms {r['arms_cm']:.3f}  "
                  f"gross frames {r['gross_frames']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
