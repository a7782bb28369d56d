"""Stick-figure pictures and animations of motions, drawn as the paper's figures are.

`render_strip` draws frames over time (one band per motion: a front view above a side view);
`render_animation` plays motions side by side as .gif/.webp/.apng, .mp4 (mp4v), .webm (VP9) or
.avi (MJPG). The pick goal is pink (RGB 255, 0, 200), the place goal cyan (RGB 0, 220, 255);
frames are numbered; inferred joints are hollow circles; highlighted frames (the labelled pick
and place) are framed in their goal's colour. Left limbs are drawn blue and right limbs orange
so that exchanged sides show at a glance.

Views: front = as seen from the sensor (image right is the sensor's right, -X; up is +Y);
side = seen from the actor's right-hand side of the room, with the sensor to the right
(image right is -Z). Each motion keeps one fixed scale and placement over all its frames, so
movement through the room shows.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.core.errors import ReachError
from reach.core.fileio import atomic_path
from reach.core.skeleton import BONES, JOINT_NAMES, KINECT_FPS, N_JOINTS

PICK_RGB = (255, 0, 200)
PLACE_RGB = (0, 220, 255)
_LEFT_RGB = (40, 90, 200)
_RIGHT_RGB = (230, 120, 20)
_MID_RGB = (50, 50, 50)
_SIDE = np.array([1 if "Left" in n else 2 if "Right" in n else 0 for n in JOINT_NAMES])
STILL = (".png", ".jpg", ".jpeg")
ANIMATED = (".gif", ".webp", ".apng")
VIDEO_CODECS = {".mp4": "mp4v", ".webm": "VP90", ".avi": "MJPG"}


def _bgr(rgb) -> tuple[int, int, int]:
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


@dataclass(frozen=True)
class Style:
    cell: int = 150  # pixels per view panel (square)
    margin: int = 28  # left margin for view names, top margin for titles
    background: tuple[int, int, int] = (255, 255, 255)
    bone_px: int = 2
    joint_px: int = 3
    goal_px: int = 6
    font_scale: float = 0.4


def _as_list(motions) -> list[np.ndarray]:
    if isinstance(motions, np.ndarray) and motions.ndim == 3:
        motions = [motions]
    out = [np.asarray(m, np.float64) for m in motions]
    for m in out:
        if m.ndim != 3 or m.shape[1:] != (N_JOINTS, 3) or not len(m):
            raise ReachError(f"a motion must be (frames, {N_JOINTS}, 3), got {m.shape}")
    return out


def _per_motion(value, n: int, name: str) -> list:
    if value is None:
        return [None] * n
    value = list(value)
    if len(value) != n:
        raise ReachError(f"{name}: need one entry per motion ({n}), got {len(value)}")
    return value


def _goal_pair(goal) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(pick, place) from None, a (6,) vector or a pair of 3-vectors (either may be None)."""
    if goal is None:
        return None, None
    if isinstance(goal, np.ndarray) and goal.shape == (6,):
        return goal[:3].astype(float), goal[3:].astype(float)
    pick, place = goal
    return (None if pick is None else np.asarray(pick, float),
            None if place is None else np.asarray(place, float))


class _Projector:
    """Front (x, y) and side (z, y) views of one motion at one fixed scale."""

    def __init__(self, motion: np.ndarray, goals, cell: int, floor_y: float | None):
        pts = [motion.reshape(-1, 3)] + [g[None] for g in goals if g is not None]
        pts = np.concatenate(pts)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if floor_y is not None:
            pts = np.concatenate([pts, [[pts[0, 0], floor_y, pts[0, 2]]]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        extent = max(float((hi - lo).max()), 0.3)
        self.scale = 0.86 * cell / extent
        self.centre = 0.5 * (lo + hi)
        self.cell = cell

    def height_px(self, y: float) -> float:
        return -(y - self.centre[1]) * self.scale + self.cell / 2

    def __call__(self, p: np.ndarray, view: str) -> np.ndarray:
        """Pixel coordinates (..., 2) within a cell."""
        c = p - self.centre
        u = -c[..., 0] if view == "front" else -c[..., 2]
        v = -c[..., 1]
        return np.stack([u, v], axis=-1) * self.scale + self.cell / 2


def _draw_figure(img, origin, proj: _Projector, view: str, pose: np.ndarray,
                 inferred: np.ndarray | None, goals, emphasis: str | None,
                 floor_y: float | None, style: Style) -> None:
    import cv2

    ox, oy = origin
    if floor_y is not None:
        y = int(round(proj.height_px(floor_y)))
        cv2.line(img, (ox, oy + y), (ox + style.cell - 1, oy + y), (170, 170, 170), 1, cv2.LINE_AA)
    px = proj(pose, view)
    pix = np.rint(px * 16).astype(np.int64) + np.array([ox, oy]) * 16  # 4 bits of subpixel
    for role, goal, rgb in (("pick", goals[0], PICK_RGB), ("place", goals[1], PLACE_RGB)):
        if goal is None:
            continue
        g = np.rint(proj(goal, view) * 16).astype(np.int64) + np.array([ox, oy]) * 16
        r = style.goal_px + (3 if emphasis == role else 0)
        cv2.circle(img, tuple(int(v) for v in g), r * 16, _bgr(rgb), -1, cv2.LINE_AA, 4)
        cv2.circle(img, tuple(int(v) for v in g), r * 16, (60, 60, 60), 1, cv2.LINE_AA, 4)
    colours = {0: _bgr(_MID_RGB), 1: _bgr(_LEFT_RGB), 2: _bgr(_RIGHT_RGB)}
    finite = np.isfinite(pose).all(axis=1)
    for child, parent in BONES:
        if finite[child] and finite[parent]:
            cv2.line(img, tuple(int(v) for v in pix[parent]), tuple(int(v) for v in pix[child]),
                     colours[_SIDE[child]], style.bone_px, cv2.LINE_AA, 4)
    for j in range(N_JOINTS):
        if not finite[j]:
            continue
        centre = tuple(int(v) for v in pix[j])
        if inferred is not None and inferred[j]:
            cv2.circle(img, centre, (style.joint_px + 2) * 16, (0, 0, 0), 1, cv2.LINE_AA, 4)
        else:
            cv2.circle(img, centre, style.joint_px * 16, colours[_SIDE[j]], -1, cv2.LINE_AA, 4)


def _text(img, text, org, style: Style, colour=(40, 40, 40), scale: float | None = None):
    import cv2
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale or style.font_scale, colour, 1,
                cv2.LINE_AA)


def _frame_border(img, origin, size, colour, thickness=3):
    import cv2
    x, y = origin
    w, h = size
    cv2.rectangle(img, (x + 1, y + 1), (x + w - 2, y + h - 2), colour, thickness)


def _columns(n_frames: int, highlight, n_columns: int) -> list[int]:
    frames = set(np.linspace(0, n_frames - 1, min(n_columns, n_frames)).round().astype(int).tolist())
    frames |= {int(f) for f in (highlight or ()) if f is not None and 0 <= f < n_frames}
    return sorted(frames)


def render_strip(motions, goals=None, highlight=None, out_png=None, *,
                 inferred=None, titles: Sequence[str] | None = None, floor_y=None,
                 columns: int = 8, frames: Sequence[Sequence[int]] | None = None,
                 style: Style = Style()) -> np.ndarray:
    """Frames over time, one band (front view above side view) per motion.

    motions: (T, 25, 3) or a list of them; goals: per motion None, a (6,) vector or a
    (pick, place) pair; highlight: per motion (pick_frame, place_frame) or None; inferred:
    per motion (T, 25) bool or None; floor_y: per motion floor height or None; frames: per
    motion the frames to draw (default `columns` evenly spaced plus the highlighted ones).
    Returns the image (BGR, uint8) and writes it to `out_png` if given.
    """
    motions, goals, highlight, inferred, titles, floor_y = _per_motion_inputs(
        motions, goals, highlight, inferred, titles, floor_y)
    n = len(motions)
    chosen = [list(f) for f in frames] if frames is not None else [
        _columns(len(m), h, columns) for m, h in zip(motions, highlight)]
    width = style.margin + max(len(c) for c in chosen) * style.cell
    band = style.margin + 2 * style.cell
    img = np.full((n * band, width, 3), style.background[::-1], np.uint8)
    for i, motion in enumerate(motions):
        top = i * band
        proj = _Projector(motion, goals[i], style.cell, floor_y[i])
        title = titles[i] or f"motion {i}"
        pick_f, place_f = (highlight[i] or (None, None))
        _text(img, f"{title}  ({len(motion)} frames)", (style.margin, top + 18), style,
              scale=style.font_scale * 1.2)
        for r, view in enumerate(("front", "side")):
            y0 = top + style.margin + r * style.cell
            _text(img, view, (2, y0 + style.cell // 2), style)
            for c, f in enumerate(chosen[i]):
                x0 = style.margin + c * style.cell
                emphasis = "pick" if f == pick_f else "place" if f == place_f else None
                _draw_figure(img, (x0, y0), proj, view, motion[f],
                             None if inferred[i] is None else inferred[i][f], goals[i],
                             emphasis, floor_y[i], style)
                if emphasis:
                    _frame_border(img, (x0, y0), (style.cell, style.cell),
                                  _bgr(PICK_RGB if emphasis == "pick" else PLACE_RGB))
                if r == 0:
                    label = f"{f}" + (f" {emphasis}" if emphasis else "")
                    _text(img, label, (x0 + 5, y0 + 14), style)
        import cv2
        cv2.line(img, (0, top + band - 1), (width, top + band - 1), (210, 210, 210), 1)
    if out_png is not None:
        write_image(out_png, img)
    return img


def _per_motion_inputs(motions, goals, highlight, inferred, titles, floor_y):
    """The drawing functions' inputs as one list entry per motion (goals as (pick, place))."""
    motions = _as_list(motions)
    n = len(motions)
    goals = [_goal_pair(g) for g in _per_motion(goals, n, "goals")]
    return (motions, goals, _per_motion(highlight, n, "highlight"), _per_motion(inferred, n, "inferred"),
            _per_motion(titles, n, "titles"), _per_motion(floor_y, n, "floor_y"))


def write_image(path, img: np.ndarray) -> None:
    import cv2

    path = Path(path)
    if path.suffix.lower() not in STILL:
        raise ReachError(f"{path}: unknown picture format {path.suffix!r} (use {', '.join(STILL)})")
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise ReachError(f"{path}: could not write the image")


def animation_frames(motions, goals=None, highlight=None, *, inferred=None, titles=None,
                     floor_y=None, style: Style = Style()) -> list[np.ndarray]:
    """One picture per frame: each motion as a front and a side view, side by side."""
    import cv2

    motions, goals, highlight, inferred, titles, floor_y = _per_motion_inputs(
        motions, goals, highlight, inferred, titles, floor_y)
    n = len(motions)
    projs = [_Projector(m, g, style.cell, fy) for m, g, fy in zip(motions, goals, floor_y)]
    width, height = n * 2 * style.cell, style.margin + style.cell + 16
    width, height = width + width % 2, height + height % 2  # codecs want even sizes
    out = []
    for t in range(max(len(m) for m in motions)):
        img = np.full((height, width, 3), style.background[::-1], np.uint8)
        for i, m in enumerate(motions):
            f = min(t, len(m) - 1)
            pick_f, place_f = (highlight[i] or (None, None))
            emphasis = "pick" if f == pick_f else "place" if f == place_f else None
            x_left = i * 2 * style.cell
            _text(img, titles[i] or f"motion {i}", (x_left + 5, 16), style)
            for v, view in enumerate(("front", "side")):
                x0 = x_left + v * style.cell
                _draw_figure(img, (x0, style.margin), projs[i], view, m[f],
                             None if inferred[i] is None else inferred[i][f], goals[i],
                             emphasis, floor_y[i], style)
                _text(img, view, (x0 + 5, height - 5), style)
            label = f"frame {f}" + (f" {emphasis}" if emphasis else "")
            _text(img, label, (x_left + style.cell + 5, 16), style,
                  colour=_bgr(PICK_RGB if emphasis == "pick" else PLACE_RGB) if emphasis
                  else (40, 40, 40))
            if emphasis:
                _frame_border(img, (x_left, style.margin), (2 * style.cell, style.cell),
                              _bgr(PICK_RGB if emphasis == "pick" else PLACE_RGB))
            if i:
                cv2.line(img, (x_left, 0), (x_left, height), (210, 210, 210), 1)
        out.append(img)
    return out


def render_animation(motions, goals=None, out_path=None, *, fps: float = KINECT_FPS, highlight=None,
                     inferred=None, titles=None, floor_y=None, hold_s: float = 0.4,
                     style: Style = Style()) -> int:
    """Write motions side by side as an animation; the format follows out_path's extension
    (.gif, .webp, .apng, .mp4, .webm, .avi). Highlighted frames are held for `hold_s` so the
    labelled moments can be seen. Returns the number of pictures written."""
    if out_path is None:
        raise ReachError("render_animation needs an output path")
    path = Path(out_path)
    ext = path.suffix.lower()
    if ext not in ANIMATED and ext not in VIDEO_CODECS:
        raise ReachError(f"{path}: unknown animation format {ext!r} (use "
                         f"{', '.join(ANIMATED + tuple(VIDEO_CODECS))})")
    pictures = animation_frames(motions, goals, highlight, inferred=inferred, titles=titles,
                                floor_y=floor_y, style=style)
    marked = set()
    for h in _per_motion(highlight, len(_as_list(motions)), "highlight"):
        marked |= {int(f) for f in (h or ()) if f is not None}
    repeat = [max(1, int(round(hold_s * fps))) if t in marked else 1 for t in range(len(pictures))]
    if ext in ANIMATED:
        _write_animated(path, pictures, repeat, fps)
    else:
        _write_video(path, pictures, repeat, fps, VIDEO_CODECS[ext])
    return len(pictures)


def _write_animated(path: Path, pictures, repeat, fps: float) -> None:
    import cv2

    anim = cv2.Animation()
    anim.frames = pictures
    anim.durations = [max(10, int(round(1000.0 * r / fps))) for r in repeat]
    anim.loop_count = 0
    with atomic_path(path) as tmp:
        if not cv2.imwriteanimation(str(tmp), anim):
            raise ReachError(f"{path}: could not write the animation")


def _write_video(path: Path, pictures, repeat, fps: float, codec: str) -> None:
    import cv2

    h, w = pictures[0].shape[:2]
    with atomic_path(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*codec), float(fps), (w, h))
        if not writer.isOpened():
            raise ReachError(f"{path}: this OpenCV cannot write {codec} video "
                             f"(try .gif or .webm)")
        try:
            for pic, r in zip(pictures, repeat):
                for _ in range(r):
                    writer.write(pic)
        finally:
            writer.release()
        if os.path.getsize(tmp) == 0:
            raise ReachError(f"{path}: the video writer produced an empty file")
