"""A take drawn with its label, for a person checking it: the actor's front and side views
over time (a strip picture) or as an animation, with the goals and the labelled frames."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from reach.capture.clean import UnusableTake, clean_track, select_actor
from reach.capture.session import Session, normalise_take_id
from reach.core.bodyframe import floor_plane
from reach.core.box import session_object
from reach.core.errors import ReachError
from reach.core.progress import NULL_PROGRESS, Progress
from reach.core.skeleton import KINECT_FPS
from reach.label.marker_goals import NoColour, open_colour
from reach.label.review import check_not_input, session_inputs
from reach.label.store import Label, LabelStore
from reach.viz.overlay import VIDEO_CODECS as OVERLAY_CODECS
from reach.viz.overlay import take_overlay_frames, write_video
from reach.viz.render import ANIMATED, STILL, VIDEO_CODECS, render_animation, render_strip, write_image

log = logging.getLogger(__name__)

FORMATS = STILL + ANIMATED + tuple(VIDEO_CODECS)


def check_format(out) -> str:
    """The picture format of `out` by its extension, or ReachError naming those there are."""
    ext = Path(out).suffix.lower()
    if ext not in FORMATS:
        raise ReachError(f"{out}: unknown picture format {ext!r} (use {', '.join(FORMATS)})")
    return ext


def floor_height(floor: np.ndarray, positions: np.ndarray) -> float | None:
    """The floor's height (camera y, metres) under the actor's median root position, from the
    floor plane the body frame is levelled by (core.bodyframe.floor_plane), or None without one."""
    plane = floor_plane(floor)
    if plane is None:
        return None
    nx, ny, nz, w = plane
    root = np.nanmedian(positions[:, 0], axis=0)
    # On the plane nx*x + ny*y + nz*z + w = 0, straight below the root.
    return float(-(w + nx * root[0] + nz * root[2]) / ny)


def take_positions(take) -> tuple[np.ndarray, np.ndarray]:
    """The actor's joints (F, 25, 3) and which were inferred, cleaned where the take allows."""
    try:
        track = clean_track(take)
        return track.positions, track.inferred
    except UnusableTake:
        joints, states, _, _ = take.track(select_actor(take))
        return joints, states == 1


def colour_panel(take, label: Label, positions, stream, obj, width: int) -> np.ndarray:
    """The colour frames at the label's pick and place frames (nearest in device time), the
    skeleton, box and goals drawn over them, side by side `width` pixels across."""
    import cv2


    ticks = np.asarray(take.timestamps, np.int64)
    wanted = [f for f in (label.pick_frame, label.place_frame) if f is not None] or [take.n_frames // 2]
    colour_ticks = np.asarray(stream.device_timestamps, np.int64)
    indices = [int(np.argmin(np.abs(colour_ticks - ticks[min(f, len(ticks) - 1)]))) for f in wanted]
    frames = list(take_overlay_frames(stream, positions, ticks, label, obj,
                                      f"take {label.take} colour", indices))
    each = width // len(frames)
    scaled = [cv2.resize(f, (each, int(round(f.shape[0] * each / f.shape[1]))), interpolation=cv2.INTER_AREA)
              for f in frames]
    panel = np.full((scaled[0].shape[0], width, 3), 255, np.uint8)
    for k, f in enumerate(scaled):
        panel[:, k * each:(k + 1) * each] = f
    return panel


def draw_take(take, label: Label, out, title: str, colour=None, obj=None) -> Path:
    """Draw a take's actor with its label: a strip picture, or an animation by extension.
    With `colour` (the take's colour stream) a picture gains, below the strip, the colour
    frames at the pick and place with the skeleton, the box and the goals drawn over them."""
    out = Path(out)
    ext = check_format(out)
    positions, inferred = take_positions(take)
    goals = (label.pick, label.place)
    highlight = (label.pick_frame, label.place_frame)
    floor_y = floor_height(take.floor, positions)
    if ext in ANIMATED or ext in VIDEO_CODECS:
        render_animation([positions], [goals], out, fps=take.fps, highlight=[highlight],
                         inferred=[inferred], titles=[title], floor_y=[floor_y])
    elif colour is None:
        render_strip([positions], [goals], highlight=[highlight], out_png=out,
                     inferred=[inferred], titles=[title], floor_y=[floor_y], columns=10)
    else:
        strip = render_strip([positions], [goals], highlight=[highlight], inferred=[inferred],
                             titles=[title], floor_y=[floor_y], columns=10)
        panel = colour_panel(take, label, positions, colour, obj, strip.shape[1])
        write_image(out, np.vstack([strip, panel]))
    return out


def show_take(session: Session, take: str, out) -> tuple[Path, bool]:
    """`reach label show`: the take drawn as the paper's figures are (front and side views,
    goals, labelled frames) into `out`. A still picture of a take with colour gains the colour
    frames at the pick and place below it; a take without colour, or whose colour cannot be
    read (a warning says why), is drawn as the skeleton alone. Returns the file written and
    whether the colour frames are in it."""
    tid = normalise_take_id(take)
    check_not_input(out, session_inputs(session, tid), "--out file")
    check_format(out)
    label = LabelStore(session.root).get(tid)
    recorded = session.read_take(tid)
    colour, obj = None, None
    if Path(out).suffix.lower() in STILL:
        try:
            colour, obj = open_colour(tid, recorded.path), session_object(session)
        except NoColour:
            pass
        except ReachError as exc:
            log.warning(f"{exc}; the skeleton alone is drawn")
    path = draw_take(recorded, label, out, f"{session.name} take {tid}: {label.status}", colour, obj)
    return path, colour is not None


def export_take_video(session: Session, take: str, out, progress: Progress = NULL_PROGRESS) -> tuple[int, float]:
    """`reach export-video`: a take's colour video with the skeleton, the detected box and the
    goals drawn over it (pick magenta, place cyan; discs the hand goals, squares the markers'),
    at the colour stream's own measured rate (it drops to 15 fps in low light). Returns the
    frames written and that rate."""
    out = Path(out)
    if out.suffix.lower() not in OVERLAY_CODECS:
        raise ReachError(f"{out}: a video is {' or '.join(OVERLAY_CODECS)}, not {out.suffix or 'no extension'!r}")
    tid = normalise_take_id(take)
    check_not_input(out, session_inputs(session, tid), "--out file")
    stream = open_colour(tid, session.take_path(tid))
    check_not_input(out, [stream.path], "--out file")
    recorded = session.read_take(tid)
    positions, _ = take_positions(recorded)
    label = LabelStore(session.root).get(tid)
    steps = np.diff(stream.times_s) if stream.n_frames > 1 else np.zeros(0)
    fps = 1.0 / float(np.median(steps)) if len(steps) and np.median(steps) > 0 else KINECT_FPS
    frames = take_overlay_frames(stream, positions, recorded.timestamps, label, session_object(session),
                                 f"take {tid} colour", warn=log.warning)
    progress.start(stream.n_frames, "Exporting", "frames")
    try:
        def counted():
            for frame in frames:
                yield frame
                progress.advance(1)
        n = write_video(out, counted(), fps)
    finally:
        progress.done()
    return n, fps
