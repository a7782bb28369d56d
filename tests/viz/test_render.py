"""Stick-figure strips and animations: goal colours, highlighted frames, inferred joints,
every container format, atomic writes and clear errors."""

import cv2
import numpy as np
import pytest

from reach.core.errors import ReachError
from reach.core.skeleton import JOINT, JOINT_NAMES, N_JOINTS, PARENTS, TOPOLOGICAL_ORDER
from reach.viz.render import PICK_RGB, PLACE_RGB, animation_frames, render_animation, render_strip

PINK_BGR = PICK_RGB[::-1]
CYAN_BGR = PLACE_RGB[::-1]


def _motion(frames=40):
    """A standing figure whose right hand sweeps out and up (camera-space-like numbers)."""
    offsets = {"SpineMid": (0, .25, 0), "SpineShoulder": (0, .22, 0), "Neck": (0, .08, 0),
               "Head": (0, .15, 0), "ShoulderLeft": (-.18, 0, 0), "ElbowLeft": (0, -.28, 0),
               "WristLeft": (0, -.25, 0), "HandLeft": (0, -.08, 0), "HandTipLeft": (0, -.07, 0),
               "ThumbLeft": (.03, -.05, -.02), "HipLeft": (-.09, -.05, 0), "KneeLeft": (0, -.42, 0),
               "AnkleLeft": (0, -.4, 0), "FootLeft": (0, -.05, -.1)}
    for name, v in list(offsets.items()):
        if "Left" in name:
            offsets[name.replace("Left", "Right")] = (-v[0], v[1], v[2])
    rest = np.zeros((N_JOINTS, 3))
    rest[0] = (0.0, 0.1, 2.5)
    for j in TOPOLOGICAL_ORDER[1:]:
        rest[j] = rest[PARENTS[j]] + offsets[JOINT_NAMES[j]]
    tau = np.linspace(0, 1, frames)[:, None]
    m = np.repeat(rest[None], frames, 0)
    for name, w in (("ElbowRight", .4), ("WristRight", .8), ("HandRight", 1), ("HandTipRight", 1),
                    ("ThumbRight", 1)):
        m[:, JOINT[name]] += w * tau * np.array([0.3, 0.5, -0.4])
    return m


def _count(img, bgr):
    return int((img == np.array(bgr, np.uint8)).all(axis=2).sum())


def test_strip_shows_goals_highlights_and_inferred_joints(tmp_path):
    m = _motion()
    goals = (m[10, JOINT["HandRight"]], m[30, JOINT["HandRight"]])
    out = tmp_path / "strip.png"
    img = render_strip([m], [goals], highlight=[(10, 30)], out_png=out, columns=6)
    assert out.exists() and not list(tmp_path.glob(".strip*"))
    back = cv2.imread(str(out))
    np.testing.assert_array_equal(back, img)
    # Goals are drawn in every cell of both views in their exact colours.
    assert _count(img, PINK_BGR) > 500 and _count(img, CYAN_BGR) > 500
    # Highlighted frames are drawn as extra columns framed in their goal's colour.
    plain = render_strip([m], [goals], columns=6)
    assert img.shape[1] > plain.shape[1]
    assert _count(img, PINK_BGR) - _count(plain, PINK_BGR) > 1000
    # Inferred joints are drawn differently (hollow circles).
    inferred = np.zeros(m.shape[:2], bool)
    inferred[:, JOINT["HandTipLeft"]] = True
    marked = render_strip([m], [goals], highlight=[(10, 30)], inferred=[inferred], columns=6)
    assert marked.shape == img.shape and (marked != img).any()


def test_strip_has_one_band_per_motion_and_accepts_six_vectors():
    m = _motion()
    g = np.concatenate([m[5, JOINT["HandRight"]], m[35, JOINT["HandRight"]]])
    one = render_strip(m, [g])
    three = render_strip([m, m[::-1], m], [g, None, g])
    assert three.shape[0] == 3 * one.shape[0] and three.shape[1] == one.shape[1]


def test_animation_frames_and_formats(tmp_path):
    m = _motion(24)
    goals = [(m[8, JOINT["HandRight"]], m[16, JOINT["HandRight"]])] * 2
    pics = animation_frames([m, m[::-1]], goals, highlight=[(8, 16), None])
    assert len(pics) == 24 and pics[0].shape[0] % 2 == 0 and pics[0].shape[1] % 2 == 0
    assert _count(pics[8], PINK_BGR) > _count(pics[7], PINK_BGR)  # the pick frame is framed
    hold = 3
    for ext in (".gif", ".mp4", ".webm"):
        out = tmp_path / f"a{ext}"
        n = render_animation([m, m[::-1]], goals, out, fps=30, highlight=[(8, 16), None],
                             hold_s=hold / 30)
        assert n == 24 and out.stat().st_size > 1000
        if ext == ".gif":
            ok, anim = cv2.imreadanimation(str(out))
            assert ok and len(anim.frames) == 24
            assert anim.durations[8] == pytest.approx(1000 * hold / 30, abs=2)
        else:
            cap = cv2.VideoCapture(str(out))
            count = 0
            while cap.read()[0]:
                count += 1
            assert count == 24 + 2 * (hold - 1)  # the two labelled frames are held
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_bad_inputs_are_one_line_errors(tmp_path):
    m = _motion(10)
    with pytest.raises(ReachError, match="unknown animation format"):
        render_animation([m], None, tmp_path / "a.txt")
    with pytest.raises(ReachError, match=r"\(frames, 25, 3\)"):
        render_strip([m[:, :10]])
    with pytest.raises(ReachError, match="one entry per motion"):
        render_strip([m, m], goals=[None])
    assert not list(tmp_path.iterdir())
