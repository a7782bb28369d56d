"""Gross-error frames near and away from the simulator's own jumps (docs/benchmarks/denoise.md).

The simulated actor's truth itself sometimes moves a joint faster than a body can (the head's
yaw snaps from one side to the other within a frame; capture/sim/body.py clips the gaze angle
relative to the trunk at +-1.2 rad, so a gaze point crossing behind or below the eyes flips it).
The sensor follows the truth there, so raw has no gross error; any method that treats the jump
as a glitch, or smooths across it, does. This splits each method's gross-error frames (any
reported joint > 10 cm from truth, truth.py's measure) into those within REACH frames of such a
truth jump and the rest.

    python -m reach.bench.denoise_snaps SESSION NAME=DENOISED_SESSION ... [--json]

prints, for raw and every denoised session (written by `reach denoise --out`), the gross frames
in all, near a truth jump and away from one.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from reach.capture.session import Session
from reach.capture.truth import read_truth
from reach.denoise.observe import observe
from reach.label.store import LabelStore

SPEED_MPS = 5.0  # a truth joint faster than this between two frames has jumped
REACH = 3        # frames either side of a jump counted as near it


def truth_jumps(truth: np.ndarray, times: np.ndarray, speed: float = SPEED_MPS) -> np.ndarray:
    """(F,) True at frames next to a step where some truth joint moves faster than `speed`."""
    v = np.linalg.norm(np.diff(truth, axis=0), axis=-1) / np.diff(times)[:, None]
    fast = (v > speed).any(1)
    out = np.zeros(len(truth), bool)
    out[1:] |= fast
    out[:-1] |= fast
    return out


def near(mask: np.ndarray, reach: int = REACH) -> np.ndarray:
    return np.convolve(mask.astype(float), np.ones(2 * reach + 1), "same") > 0


def gross_frames(track, truth, valid, present, threshold: float = 0.10) -> np.ndarray:
    d = np.where(valid, np.linalg.norm(track - truth, axis=-1), 0.0)
    return (d > threshold).any(1) & present


def split(session, denoised: dict[str, str | Path]) -> dict:
    """Per method: gross frames in all, near a truth jump, away; and the truth jumps counted."""
    src = Session.open(session)
    labels = LabelStore(src.root).load()
    outs = {name: Session.open(path) for name, path in denoised.items()}
    counts = {name: {"gross_frames": 0, "near_truth_jumps": 0, "away": 0} for name in ("raw", *denoised)}
    jumps = frames = takes = 0
    for path in src.take_paths():
        tid = path.stem
        if tid not in labels or not all((o.root / "takes" / f"{tid}.arrows").is_file() for o in outs.values()):
            continue
        obs = observe(src.read_take(tid), labels[tid], 32)
        truth = read_truth(src.truth_path(tid)).positions.astype(np.float64)
        zone = near(truth_jumps(truth, obs.times))
        jumps += int(zone.any())
        frames += int(obs.present.sum())
        takes += 1
        tracks = {"raw": obs.raw}
        for name, out in outs.items():
            tracks[name] = out.read_take(tid).joints.reshape(-1, 25, 3).astype(np.float64)
        for name, track in tracks.items():
            g = gross_frames(track, truth, obs.valid, obs.present)
            counts[name]["gross_frames"] += int(g.sum())
            counts[name]["near_truth_jumps"] += int((g & zone).sum())
            counts[name]["away"] += int((g & ~zone).sum())
    return {"session": str(src.root), "takes": takes, "frames": frames, "takes_with_truth_jumps": jumps,
            "speed_mps": SPEED_MPS, "reach_frames": REACH, "methods": counts}


def main(argv: list[str]) -> int:
    args = [a for a in argv if a != "--json"]
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    named = dict(a.split("=", 1) for a in args[1:])
    figures = split(args[0], named)
    if "--json" in argv:
        print(json.dumps(figures, indent=2))
    else:
        print(f"{figures['takes']} takes, {figures['frames']} frames, "
              f"{figures['takes_with_truth_jumps']} takes with a truth joint faster than {SPEED_MPS:g} m/s")
        for name, c in figures["methods"].items():
            print(f"{name:<14}{c['gross_frames']:>5} gross frames: {c['near_truth_jumps']:>4} near a truth jump, "
                  f"{c['away']:>4} away")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
