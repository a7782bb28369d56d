"""What the colour camera saw, with what reach made of it drawn over: the skeleton projected
through the colour camera model, the box where its markers put it (its edges), and the goals
in the label's colours (pick magenta, place cyan, as in every other figure): the hand goals
as filled discs, the marker-measured resting places as squares.

Used by `reach export-video` (a take's colour video) and `reach label show` (the colour frame
beside the skeleton).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reach.capture.colour import ColourError
from reach.core.box import ObjectDescription
from reach.core.camera import CameraModel
from reach.core.errors import ReachError
from reach.core.fileio import atomic_path
from reach.core.lazy import lazy_module
from reach.core.skeleton import BONES
from reach.markers.detect import DetectionError, Detector, check_detection
from reach.markers.pose import BoxPose, box_pose, detection_camera
from reach.viz.render import PICK_RGB, PLACE_RGB

cv2 = lazy_module("cv2")

VIDEO_CODECS = {".mp4": "mp4v", ".avi": "MJPG"}
_SKELETON_BGR = (240, 240, 240)
_BOX_BGR = (60, 220, 60)


def _bgr(rgb) -> tuple[int, int, int]:
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


def _pt(p) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def _box_edges(obj: ObjectDescription, pose: BoxPose) -> np.ndarray:
    """The box's 12 edges (12, 2, 3) in skeleton camera space."""
    half = 0.5 * np.array(obj.size)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    world = pose.centre + corners @ pose.rotation.T
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.count_nonzero(corners[a] != corners[b]) == 1]
    return np.array([[world[a], world[b]] for a, b in pairs])


def draw_overlay(image: np.ndarray, camera: CameraModel, joints=None, box: BoxPose | None = None,
                 obj: ObjectDescription | None = None, hand_goals=(None, None),
                 marker_goals=(None, None)) -> np.ndarray:
    """A copy of `image` (BGR, the camera's resolution) with the skeleton (25, 3), the box and
    the goals (pick, place; skeleton camera space, metres) drawn over it."""
    out = image.copy()
    scale = max(1, int(round(out.shape[1] / 640)))
    if joints is not None and np.isfinite(joints).all():
        uv, z = camera.project(np.asarray(joints, float))
        for child, parent in BONES:
            if z[child] > 0.1 and z[parent] > 0.1:
                cv2.line(out, _pt(uv[child]), _pt(uv[parent]), _SKELETON_BGR, 2 * scale, cv2.LINE_AA)
    if box is not None and obj is not None:
        for a, b in _box_edges(obj, box):
            (ua, ub), z = camera.project(np.stack([a, b]))
            if (z > 0.1).all():
                cv2.line(out, _pt(ua), _pt(ub), _BOX_BGR, 2 * scale, cv2.LINE_AA)
    r = 7 * scale
    for goal, rgb in zip(hand_goals, (PICK_RGB, PLACE_RGB)):
        if goal is not None:
            uv, z = camera.project(np.asarray(goal, float))
            if z > 0.1:
                cv2.circle(out, _pt(uv), r, _bgr(rgb), -1, cv2.LINE_AA)
    for goal, rgb in zip(marker_goals, (PICK_RGB, PLACE_RGB)):
        if goal is not None:
            uv, z = camera.project(np.asarray(goal, float))
            if z > 0.1:
                x, y = _pt(uv)
                cv2.rectangle(out, (x - r, y - r), (x + r, y + r), _bgr(rgb), 2 * scale)
    return out


def frame_box(detection, camera: CameraModel, obj: ObjectDescription, where: str) -> BoxPose | None:
    """The box's pose from one stored detection (None without one, or no box marker seen)."""
    if detection is None:
        return None
    ids, corners = check_detection(detection, where)
    cam = detection_camera(detection, camera, where)
    if not ids:
        return None
    return box_pose(ids, corners, cam, obj)


def take_overlay_frames(stream, joints: np.ndarray, skeleton_ticks: np.ndarray, label,
                        obj: ObjectDescription, where: str, indices=None, warn=None):
    """Per colour frame of `stream` (capture.colour.ColourStream; those at `indices`, else
    all) the frame with its overlay: the skeleton frame nearest in device time (`joints`
    (F, 25, 3) at `skeleton_ticks`), the box from the frame's stored detections (or, where
    none were stored, from detecting again in the stored frame), the label's goals.

    With `warn`, a frame whose stored detections are malformed is drawn without the box, and
    a frame the stream refuses to decode (capture.colour: not a JPEG, or declaring more than
    the camera's size) is shown as a blank frame of the last good frame's size (left out
    before the first good one); each kind is said once (warn(line) for the first such frame,
    one more line counting the others at the end). Without `warn`, their errors are raised."""
    camera = CameraModel.from_metadata(stream.metadata.get("colour_camera"), where)
    ticks = np.asarray(skeleton_ticks, np.int64)
    hand = (label.pick, label.place)
    marker = (label.marker_pick, label.marker_place)
    detector = None
    bad_frames = 0
    refused: list[int] = []
    last_size = None
    for i in (range(stream.n_frames) if indices is None else indices):
        try:
            image = stream.frame(i)
        except ColourError as exc:
            if warn is None:
                raise
            refused.append(i)
            if len(refused) == 1:
                warn(f"{exc}; shown as a blank frame")
            if last_size is not None:
                yield np.full((*last_size, 3), 40, np.uint8)
            continue
        h, w = image.shape[:2]
        last_size = (h, w)
        cam = camera if (w, h) == (camera.width, camera.height) else camera.scaled(w, h)
        j = int(np.clip(np.searchsorted(ticks, stream.device_timestamps[i]), 0, len(ticks) - 1))
        if j > 0 and abs(ticks[j - 1] - stream.device_timestamps[i]) < abs(ticks[j] - stream.device_timestamps[i]):
            j -= 1
        detection = stream.detections(i)
        if detection is None:  # none stored: found again in the stored frame, less accurately
            detector = detector or Detector()
            detection = detector(image)
        try:
            box = frame_box(detection, camera, obj, f"{where}: frame {i}")
        except DetectionError as exc:
            if warn is None:
                raise
            bad_frames += 1
            if bad_frames == 1:
                warn(f"{exc}; drawn without the box")
            box = None
        yield draw_overlay(image, cam, joints[j], box, obj, hand, marker)
    if bad_frames > 1:
        warn(f"{where}: {bad_frames - 1} more frame(s) with unusable detections, drawn without the box")
    if len(refused) > 1:
        warn(f"{where}: {len(refused) - 1} more colour frame(s) refused, shown as blank frames")


def write_video(path, frames, fps: float) -> int:
    """Frames (an iterable of same-size BGR images) as a video at `path` (.mp4 or .avi),
    written whole or not at all. Returns the number of frames."""
    path = Path(path)
    codec = VIDEO_CODECS.get(path.suffix.lower())
    if codec is None:
        raise ReachError(f"{path}: a video is {' or '.join(VIDEO_CODECS)}, not {path.suffix!r}")
    n = 0
    with atomic_path(path) as tmp:
        writer = None
        try:
            for frame in frames:
                if writer is None:
                    h, w = frame.shape[:2]
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*codec), float(fps), (w, h))
                    if not writer.isOpened():
                        raise ReachError(f"{path}: this OpenCV cannot write {codec} video (try .avi)")
                writer.write(frame)
                n += 1
        finally:
            if writer is not None:
                writer.release()
        if not n:
            raise ReachError(f"{path}: no frames to write")
    return n
