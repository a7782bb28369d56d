"""Labels measured against simulated truth: each simulated take's takes/NNNN.truth.npz (what the
simulator did: the grasp and release frames, the goals, the hands, the segment and the object's
resting places) beside the labels the automatic pass proposed. `reach label auto --check-truth`
and the demo report these figures; a recorded session has no truth and nothing to check.
"""

from __future__ import annotations

import numpy as np

from reach.capture.truth import read_truth
from reach.label.store import Label

# The limits `label auto --check-truth` judges the automatic pass by (goal error against the
# simulator's truth, cm): the label-pass acceptance of the labelling issue.
CHECK_MEDIAN_LIMIT_CM, CHECK_P95_LIMIT_CM = 3.0, 8.0


def load_truth(path) -> dict:
    """A take's simulated truth (takes/NNNN.truth.npz) as {name: array}, read and checked by the
    one truth reader (capture.truth)."""
    return read_truth(path).arrays()


def _session_truths(session) -> dict[str, dict]:
    """The simulated truth of each of a session's takes that has one (takes/NNNN.truth.npz)."""
    truths = {}
    for path in session.take_paths():
        tp = session.truth_path(path.stem)
        if tp.exists():
            truths[path.stem] = load_truth(tp)
    return truths


def session_truth_errors(session, store) -> dict:
    """truth_errors over a session's takes that carry simulated truth (takes/NNNN.truth.npz)."""
    return truth_errors(store.load(), _session_truths(session))


def session_marker_truth_errors(session, store) -> dict:
    """marker_truth_errors over a session's takes whose truth has the object's resting places."""
    return marker_truth_errors(store.load(), _session_truths(session))


# --- the checks ---------------------------------------------------------------------------
def truth_errors(labels: dict[str, Label], truths: dict[str, dict]) -> dict:
    """Goal errors of labels against sim truth (takes with both), pooled and per goal."""
    rows = []
    for tid, truth in sorted(truths.items()):
        label = labels.get(tid)
        if label is None or label.pick is None or label.place is None:
            continue
        e_pick = float(np.linalg.norm(np.subtract(label.pick, truth["pick"])))
        e_place = float(np.linalg.norm(np.subtract(label.place, truth["place"])))
        rows.append({
            "take": tid, "pick_error_m": e_pick, "place_error_m": e_place,
            "pick_frame_error": (None if label.pick_frame is None
                                 else int(label.pick_frame) - int(truth["pick_frame"])),
            "place_frame_error": (None if label.place_frame is None
                                  else int(label.place_frame) - int(truth["place_frame"])),
            "hands_right": label.hands == str(truth["hands"]),
            "segment_error": (None if label.segment is None or truth.get("segment") is None
                              else [int(label.segment[0]) - int(truth["segment"][0]),
                                    int(label.segment[1]) - int(truth["segment"][1])]),
            "review": label.review,
        })
    if not rows:
        return {"takes": 0}
    goal = np.array([[r["pick_error_m"], r["place_error_m"]] for r in rows])
    pooled = goal.ravel()
    frames = np.array([[abs(r["pick_frame_error"] or 0), abs(r["place_frame_error"] or 0)] for r in rows])

    def cm(x):
        return round(float(x) * 100, 2)

    out = {
        "takes": len(rows),
        "truth_takes": len(truths),
        "median_goal_error_cm": cm(np.median(pooled)),
        "p95_goal_error_cm": cm(np.percentile(pooled, 95)),
        "max_goal_error_cm": cm(pooled.max()),
        "median_pick_error_cm": cm(np.median(goal[:, 0])),
        "median_place_error_cm": cm(np.median(goal[:, 1])),
        "median_frame_error": float(np.median(frames)),
        "hands_correct": round(float(np.mean([r["hands_right"] for r in rows])), 4),
        "flagged_for_review": int(sum(r["review"] for r in rows)),
        "worst": sorted(rows, key=lambda r: -max(r["pick_error_m"], r["place_error_m"]))[:5],
    }
    seg = [r["segment_error"] for r in rows if r["segment_error"] is not None]
    if seg:
        seg = np.abs(np.array(seg))
        out["median_segment_error_frames"] = [float(np.median(seg[:, 0])), float(np.median(seg[:, 1]))]
    confident = goal[[not r["review"] for r in rows]].ravel()
    if len(confident):
        out["confident_median_goal_error_cm"] = cm(np.median(confident))
        out["confident_p95_goal_error_cm"] = cm(np.percentile(confident, 95))
    out["limits_cm"] = {"median": CHECK_MEDIAN_LIMIT_CM, "p95": CHECK_P95_LIMIT_CM}
    out["passes"] = (out["median_goal_error_cm"] <= CHECK_MEDIAN_LIMIT_CM
                     and out["p95_goal_error_cm"] <= CHECK_P95_LIMIT_CM)
    return out


def marker_truth_errors(labels: dict[str, Label], truths: dict[str, dict]) -> dict:
    """Marker-measured object positions against the sim's object_pick/object_place (takes
    whose truth has them), beside how many takes had marker goals at all."""
    errs, found, total = [], 0, 0
    for tid, truth in sorted(truths.items()):
        if "object_pick" not in truth:
            continue
        total += 1
        label = labels.get(tid)
        if label is None or label.marker_pick is None or label.marker_place is None:
            continue
        found += 1
        errs += [float(np.linalg.norm(np.subtract(label.marker_pick, truth["object_pick"]))),
                 float(np.linalg.norm(np.subtract(label.marker_place, truth["object_place"])))]
    if not total:
        return {"takes": 0}
    out = {"takes": total, "found_fraction": round(found / total, 4),
           "measured_against": "the box centre where the simulation rested it (object_pick, "
                               "object_place), not the hand's grasp point"}
    if errs:
        e = np.array(errs) * 100
        out.update(median_cm=round(float(np.median(e)), 2), p95_cm=round(float(np.percentile(e, 95)), 2))
        out["passes"] = out["median_cm"] <= 1.0 and out["p95_cm"] <= 2.5 and found / total >= 0.98
    return out
