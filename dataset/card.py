"""The dataset card: DATASET/README.md, written for a person deciding whether to use the data."""

from __future__ import annotations

from collections import Counter

from reach.core.skeleton import JOINT_NAMES, PARENTS


def _table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def dataset_card(manifest: dict, takes) -> str:
    """README text from the manifest and the prepared takes (PreparedTake objects)."""
    m = manifest
    originals = [t for t in takes if not t.mirrored]
    by_source = Counter(t.label_source for t in originals)
    by_hands = Counter(t.hands for t in originals)
    recovered = sum(t.recovered for t in originals)
    durations = [t.duration_s for t in originals]
    reasons = Counter(_reason_kind(lo["reason"]) for lo in m["left_out"])
    sessions = m["sessions"]

    out = [
        "# Reach-and-place dataset",
        "",
        f"Built by reach {m['reach_version']} (`reach build-dataset`, dataset schema "
        f"{m['schema_version']}). One row of `takes.parquet` per take; `manifest.json` holds the "
        "skeleton, shape, reference pose, normalisation, goal range and the sha256 of every "
        "input and output.",
        "",
        "## What was recorded",
        "",
        "Each take is one reach-and-place action: the actor stands, reaches a pick goal, grasps, "
        "carries, releases at a place goal and returns to rest, recorded by a Kinect v2 style "
        "body tracker (25 joints, camera space, about 30 Hz).",
        "",
        _table(["session", "subject (pseudonym)", "operator", "sensor", "created", "consent recorded"],
               [[s["name"], s.get("subject") or "", s.get("operator") or "",
                 (s.get("sensor") or {}).get("kind") or "", s.get("created") or "",
                 s.get("consent_recorded")] for s in sessions]),
        "",
        "## Colour video",
        "",
        _video_paragraph(sessions),
        "",
        "## Labels",
        "",
        "Pick and place frames, goals and the action segment come from `labels.csv` in each "
        "session: proposed automatically from the hand kinematics (`reach label auto`) and "
        "checked by people (`reach label review`, `reach label set`).",
        "",
        f"- confirmed by a person: {by_source.get('confirmed', 0)}",
        f"- automatic proposals used as they are: {by_source.get('auto', 0)}",
        "- hands: " + ", ".join(f"{k} {v}" for k, v in sorted(by_hands.items())),
        f"- recovered takes (recording cut short, read as far as whole): {recovered}",
        "",
        "## Counts and splits",
        "",
        f"- takes used: {len(originals)} (of {len(m['inputs'])} input takes)",
        f"- mirrored copies added: {m['mirrored_takes']}",
        f"- train: {m['splits']['train']}, val: {m['splits']['val']}, test: {m['splits'].get('test', 0)} "
        f"(split by take with seed "
        f"{m['seed']}; a take and its mirror image share a split)",
        f"- frames per take: {m['frames']} (trimmed to the action segment and resampled on the "
        f"timestamps from about {m['source_fps']} Hz)",
        f"- action duration: mean {sum(durations) / len(durations):.2f} s, "
        f"min {min(durations):.2f} s, max {max(durations):.2f} s",
        "",
        "## Frame and units",
        "",
        m["frame"],
        "",
        f"Units: {m['units']}. Goals: `pick`/`place` are the retargeted hand positions at the "
        "labelled frames (the midpoint of both hands for two-handed carries), so every take "
        "reaches its own goals; `pick_raw`/`place_raw` are the labelled goals in the same frame.",
        "",
        "## Skeleton",
        "",
        "Kinect v2 joint order; parents follow the SDK's 24 bones rooted at SpineBase. Bone "
        "lengths are the dataset shape (means over training takes and frames); `positions` are "
        "retargeted to them, `positions_raw` are not.",
        "",
        _table(["joint", "name", "parent", "bone length (m)"],
               [[j, JOINT_NAMES[j], PARENTS[j] if PARENTS[j] >= 0 else "-",
                 f"{m['bone_lengths'][j]:.4f}"] for j in range(len(JOINT_NAMES))]),
        "",
        "## Cleaning",
        "",
        "NotTracked joints and frames without the actor are filled by interpolation in time; "
        "inferred joints are kept and counted; left/right limb exchanges are put back; joints "
        "that jump faster than a body moves are repaired by interpolation. Takes beyond repair "
        "are left out.",
        "",
        _table(["measure", "count"], [[k.replace("_", " "), v] for k, v in m["cleaning"].items()]),
        "",
        "## Left out",
        "",
    ]
    if m["left_out"]:
        out += [_table(["reason", "takes"], [[k, v] for k, v in sorted(reasons.items())]), "",
                _table(["session", "take", "reason"],
                       [[lo["session"], lo["take"], lo["reason"]] for lo in m["left_out"]])]
    else:
        out.append("Nothing: every input take was used.")
    return "\n".join(out) + "\n"


def _video_paragraph(sessions) -> str:
    """Whether the sessions held colour video. The dataset itself never does: video shows
    the person, and build-dataset reads only the skeleton streams."""
    held = [(s["name"], s.get("video") or {}) for s in sessions]
    with_video = [(n, v) for n, v in held if v.get("colour_takes") or v.get("colour_takes_stripped")]
    text = "This dataset holds no colour video (build-dataset never copies it). "
    if not with_video:
        return text + "None of its sessions held colour video."
    parts = []
    for name, v in with_video:
        part = f"{name}: {v.get('colour_takes', 0)} take(s) with colour"
        if v.get("colour_takes_stripped"):
            part += f", {v['colour_takes_stripped']} take(s) stripped of colour (reach strip-colour)"
        part += ", video consent recorded" if v.get("video_consent_recorded") else ", no video consent recorded"
        parts.append(part)
    return text + "Sessions that held colour video when it was built: " + "; ".join(parts) + "."


def _reason_kind(reason: str) -> str:
    for prefix in ("damaged", "rejected at capture", "label rejected", "unlabeled"):
        if reason.startswith(prefix):
            return prefix
    return "cleaning or label problem"
