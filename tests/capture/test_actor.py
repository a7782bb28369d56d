"""One rule for which body is the actor, used alike by quality figures and by cleaning.

The take built here is one where the two old rules disagreed: a second person stands off to
the side, 1.5 m left and 1 m further back, and is tracked in every frame; the actor stands at
the protocol's spot and is tracked in 90 of the 100 frames (the tracker lost them for the last
ten). quality.py used to take the most-tracked body (the bystander); cleaning took the one
nearest the centre among those tracked nearly as long (the actor).
"""

from pathlib import Path

import numpy as np
from cli_helpers import reach, reach_json

from reach.capture.actor import select_actor
from reach.capture.clean import clean_track
from reach.capture.kinectreader import parse_kinectreader_csv
from reach.capture.ntu import NtuRecording, format_ntu_skeleton
from reach.capture.quality import take_quality
from reach.capture.session import Session
from reach.capture.takefile import read_take

REAL = Path(__file__).resolve().parents[2] / "fixtures" / "real-kinect" / "Laban_Ges03_drawlines.csv"
ACTOR_ID, BYSTANDER_ID = 72057594037931200, 72057594037931100  # the bystander's id is smaller
FRAMES, ACTOR_FRAMES = 100, 90


def two_person_recording(path: Path) -> tuple[NtuRecording, int]:
    """An NTU recording of a real captured person (the actor, at about x 0, z 2.6 m) and the
    same motion shifted to one side and back (the bystander); the actor's inferred joint
    samples are counted from the input."""
    real = parse_kinectreader_csv(REAL.read_bytes(), REAL)
    actor_joints, actor_states = real.joints[:FRAMES], real.states[:FRAMES]
    bystander = actor_joints + np.array([1.5, 0.0, 1.0], np.float32)
    rows_frame, rows_id, joints, states = [], [], [], []
    for f in range(FRAMES):
        rows_frame.append(f), rows_id.append(BYSTANDER_ID), joints.append(bystander[f])
        states.append(np.full(25, 2, np.int8))
        if f < ACTOR_FRAMES:
            rows_frame.append(f), rows_id.append(ACTOR_ID), joints.append(actor_joints[f])
            states.append(actor_states[f])
    rec = NtuRecording(path, FRAMES, np.array(rows_frame, np.int32), np.array(rows_id, np.int64),
                       np.array(joints, np.float32), np.array(states, np.int8),
                       np.zeros((len(rows_id), 4), np.int8))
    path.write_bytes(format_ntu_skeleton(rec))
    return rec, int((actor_states[:ACTOR_FRAMES] == 1).sum())


def test_quality_and_cleaning_choose_the_same_actor(tmp_path):
    source = tmp_path / "S001C001P001R001A006.skeleton"
    _, actor_inferred = two_person_recording(source)
    session = tmp_path / "S"
    reach("import", session, source, "--format", "ntu")
    take = read_take(Session.open(session).take_paths()[0])
    # The old quality rule (most frames) would have taken the bystander.
    assert take.body_ids()[0] == BYSTANDER_ID
    assert select_actor(take) == ACTOR_ID
    assert clean_track(take).tracking_id == ACTOR_ID
    q = take_quality(take)
    assert q["joint_samples"] == ACTOR_FRAMES * 25
    assert q["inferred_samples"] == actor_inferred > 0
    out = reach_json("info", session, "--quality", "--json")
    assert out["takes"][0]["inferred_samples"] == actor_inferred
    assert out["takes"][0]["multi_body_frames"] == ACTOR_FRAMES


def test_a_body_tracked_far_longer_is_the_actor_wherever_it_stands(tmp_path):
    source = tmp_path / "S001C001P001R001A006.skeleton"
    rec, _ = two_person_recording(source)
    # Keep only 40 of the actor's frames: under 80 % of the bystander's 100, no longer a candidate.
    keep = (rec.body_ids == BYSTANDER_ID) | (rec.body_frame < 40)
    short = NtuRecording(source, FRAMES, rec.body_frame[keep], rec.body_ids[keep], rec.joints[keep],
                         rec.states[keep], rec.hands[keep])
    source.write_bytes(format_ntu_skeleton(short))
    session = tmp_path / "S"
    reach("import", session, source, "--format", "ntu")
    take = read_take(Session.open(session).take_paths()[0])
    assert select_actor(take) == BYSTANDER_ID
