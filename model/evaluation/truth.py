"""On simulated data, the held-out takes' noise-free truth, put through the dataset's own rule
(reach.dataset.segment.segment_and_resample) so that it lines up with the takes frame by frame:
the measures can then say how much of the real takes' jitter is sensor noise."""

from __future__ import annotations

import numpy as np

from reach.capture.session import Session
from reach.capture.truth import read_truth
from reach.dataset.representation import retarget
from reach.dataset.segment import seconds_from_start, segment_and_resample
from reach.label.store import LabelStore
from reach.model.evaluation.data import EvalData
from reach.model.evaluation.provenance import find_sessions

DURATION_TOLERANCE_S = 1e-3  # a truth segment this far from the recorded duration was relabelled


def add_simulated_truth(data: EvalData, search=()) -> None:
    """Set data.truth, truth_fps and truth_ids from the held-out takes' truth files.

    Only on simulated data. Each take's truth is trimmed and resampled as the builder did
    (segment_and_resample with the take's label) and set to the dataset's shape as its
    positions are. Mirror images are left out (they repeat a take). The floor levelling is
    not applied: it is a rotation, which neither jitter nor the spectral measures see.

    A take whose truth file is missing, or whose label no longer gives the duration the
    dataset recorded (relabelled since the build), is skipped; report.json counts the takes
    used.
    """
    if data.kind != "simulated":
        return

    sessions = find_sessions(data.manifest, data.path, search)
    rotations = data.manifest.reference_rotations
    opened: dict[str, tuple[Session, dict]] = {}  # session name -> (session, its labels)
    motions, fps, ids = [], [], []
    val = data.held_out
    for i, take_id in enumerate(val.take_ids):
        name = val.sessions[i]
        if val.mirrored[i] or name not in sessions:
            continue
        if name not in opened:
            opened[name] = Session.open(sessions[name]), LabelStore(sessions[name]).load()
        session, labels = opened[name]
        take = take_id.split("/", 1)[1]
        truth_path = session.truth_path(take)
        if not truth_path.exists():
            continue
        label = labels.get(take)
        if label is None or label.pick_frame is None or label.place_frame is None:
            continue
        truth = read_truth(truth_path)
        positions = truth.positions.astype(np.float64)
        times = seconds_from_start(truth.timestamps)
        resampled, segment = segment_and_resample(times, positions, label.pick_frame, label.place_frame,
                                                  label.segment, data.frames)
        if abs(segment.span_s - val.duration_s[i]) > DURATION_TOLERANCE_S:
            continue
        motions.append(retarget(resampled - resampled[0, 0], data.bone_lengths, rotations))
        fps.append(data.frames / segment.span_s)
        ids.append(take_id)
    if motions:
        data.truth, data.truth_fps, data.truth_ids = np.stack(motions), np.array(fps), ids


__all__ = ["add_simulated_truth"]
