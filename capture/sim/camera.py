"""The simulated colour camera: a plausible Kinect v2 colour view of a simulated take.

The camera is the Kinect v2's colour camera: 1920x1080, about 84 degrees wide (fx about
1066 px), mounted beside the depth camera, about 5 cm towards the sensor's right (-x in the
skeleton's camera space) and looking the same way. The scene: a floor and a wall behind the
actor, the actor as shaded limbs and head drawn from its true pose, and the object, a box with
the session's ArUco markers on its faces (resting at the pick, carried by the hand, resting at
the place). What makes detection hard is modelled, not avoided: lighting that drifts and
jumps, sensor noise, motion blur while the box moves, the arm hiding markers while it holds the
box, and JPEG compression (quality 90) as the frames are stored.

The interface the colour source calls once per frame is `render_colour` (below); the
object's pose per frame comes from `object_track`, which follows the sim's truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from reach.capture.colour import nominal_kinect2_camera
from reach.core.box import ObjectDescription
from reach.core.camera import CameraModel
from reach.core.lazy import lazy_module
from reach.core.skeleton import BONES, JOINT, hand_point

cv2 = lazy_module("cv2")

# The Kinect v2 colour camera as the simulator sees it: the one nominal model of
# capture/colour.py (1920x1080, about 84 degrees across, 5.2 cm beside the depth camera).
KINECT_V2_COLOUR = CameraModel.from_metadata(nominal_kinect2_camera(), "nominal Kinect v2 colour camera")
JPEG_QUALITY = 90
WALL_Z_M = 4.2  # the wall behind the actor, metres from the sensor

_HEAD_RADIUS_M = 0.105
_LIMB_RADIUS_M = {  # by the bone's child joint; the default for the rest
    "SpineMid": 0.13, "SpineShoulder": 0.12, "Neck": 0.05, "Head": 0.05,
    "HipLeft": 0.08, "HipRight": 0.08, "KneeLeft": 0.07, "KneeRight": 0.07,
    "AnkleLeft": 0.05, "AnkleRight": 0.05, "ShoulderLeft": 0.06, "ShoulderRight": 0.06,
    "ElbowLeft": 0.045, "ElbowRight": 0.045, "WristLeft": 0.035, "WristRight": 0.035,
}
_LIMB_COLOURS = {"skin": (120, 150, 205), "shirt": (150, 90, 60), "trousers": (60, 55, 50)}
_SKIN = {"Head", "Neck", "HandLeft", "HandRight", "HandTipLeft", "HandTipRight", "ThumbLeft",
         "ThumbRight", "WristLeft", "WristRight"}
_TROUSERS = {"HipLeft", "HipRight", "KneeLeft", "KneeRight", "AnkleLeft", "AnkleRight",
             "FootLeft", "FootRight"}
_CARDBOARD = np.array([95, 140, 180], float)  # BGR
_LIGHT_DIR = np.array([0.3, 0.8, -0.5]) / np.linalg.norm([0.3, 0.8, -0.5])  # from above, front


@dataclass(frozen=True)
class Lighting:
    """One frame's light: overall gain, a colour cast (BGR gains), sensor noise (grey levels,
    one sigma) and exposure time (s), which sets the motion blur."""

    gain: float = 1.0
    cast: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise: float = 3.0
    exposure_s: float = 0.015


def lighting_over(rng: np.random.Generator, n_frames: int) -> list[Lighting]:
    """A take's lighting: a slow drift, and now and then a light switched on or off (a step
    in gain); dimmer light means longer exposure (more blur) and more noise."""
    t = np.arange(n_frames)
    gain = rng.uniform(0.7, 1.15) * (1 + 0.08 * np.sin(2 * np.pi * t / rng.uniform(90, 300) + rng.uniform(0, 6)))
    if n_frames > 10 and rng.random() < 0.5:
        at = int(rng.integers(0, n_frames))
        gain[at:] *= rng.uniform(0.6, 0.85) if rng.random() < 0.5 else rng.uniform(1.15, 1.35)
    cast = tuple(float(v) for v in rng.uniform(0.9, 1.1, 3))
    out = []
    for g in np.clip(gain, 0.35, 1.5):
        out.append(Lighting(gain=float(g), cast=cast, noise=float(2.0 + 3.0 / g),
                            exposure_s=float(np.clip(0.012 / g, 0.006, 0.033))))
    return out


@dataclass
class ObjectTrack:
    """The box over a take: per frame its centre (skeleton camera space, m), rotation (box
    frame -> camera space) and velocity (m/s); where it rests before and after the carry."""

    centres: np.ndarray  # (F, 3)
    rotations: np.ndarray  # (F, 3, 3)
    velocities: np.ndarray  # (F, 3)
    object_pick: np.ndarray
    object_place: np.ndarray
    offset: np.ndarray  # box centre minus the grasp point (the carrying hand, or both's midpoint)


def grip_offset(hands: str, obj: ObjectDescription, rng: np.random.Generator) -> np.ndarray:
    """Box centre relative to the grasp point: one hand grips the box by its top, so the
    centre lies half a box height and a palm below the hand; two hands hold it by its sides,
    a little above the centre. A few centimetres of slack either way."""
    below = obj.held_below(hands)
    return np.array([rng.normal(0, 0.012), -below + rng.normal(0, 0.008), rng.normal(0, 0.012)])


def yaw_rotation(yaw: float) -> np.ndarray:
    """The box frame turned by yaw about the up axis, its front facing the sensor at yaw 0
    (the box's +z, its front, points to the skeleton's -z, towards the sensor)."""
    c, s = np.cos(yaw), np.sin(yaw)
    face_sensor = np.diag([-1.0, 1.0, -1.0])
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ face_sensor


def object_track(positions: np.ndarray, times_s: np.ndarray, hands: str, pick_frame: int,
                 place_frame: int, offset: np.ndarray, yaws: tuple[float, float]) -> ObjectTrack:
    """The box resting at the pick until the grasp, following the grasp point (plus `offset`)
    while carried, resting at the place from the release on. `positions` (F, 25, 3) are the
    true joints; yaw turns from yaws[0] to yaws[1] over the carry."""

    grasp = hand_point(np.asarray(positions, float), hands)
    n = len(grasp)
    centres = grasp + offset
    centres[:pick_frame] = centres[pick_frame]
    centres[place_frame:] = centres[place_frame]
    u = np.clip((np.arange(n) - pick_frame) / max(place_frame - pick_frame, 1), 0, 1)
    u = u ** 3 * (10 - 15 * u + 6 * u ** 2)
    rotations = np.stack([yaw_rotation(yaws[0] + (yaws[1] - yaws[0]) * v) for v in u])
    velocities = np.gradient(centres, times_s, axis=0) if n > 1 else np.zeros_like(centres)
    return ObjectTrack(centres, rotations, velocities, centres[pick_frame].copy(),
                       centres[place_frame].copy(), np.asarray(offset, float))


# --- drawing -------------------------------------------------------------------------------
@lru_cache(maxsize=4)
def _background(camera: CameraModel, floor_y: float) -> np.ndarray:
    """Floor (grey tiles) and wall (pale, with a skirting board) as the camera sees them."""
    v, u = np.mgrid[0:camera.height, 0:camera.width].astype(np.float32)
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1)
    m = camera.colour_to_camera
    d = rays @ m[:3, :3].T.astype(np.float32)  # ray directions in skeleton space
    o = m[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[..., 1] < -1e-6, (floor_y - o[1]) / d[..., 1], np.inf)
        t_wall = np.where(d[..., 2] > 1e-6, (WALL_Z_M - o[2]) / d[..., 2], np.inf)
    floor = t_floor < t_wall
    p = o + d * np.minimum(t_floor, t_wall)[..., None]
    img = np.empty((camera.height, camera.width, 3), np.float32)
    tiles = ((np.floor(p[..., 0] / 0.5) + np.floor(p[..., 2] / 0.5)) % 2)[..., None]
    img[:] = np.array([205, 210, 215], np.float32) * (1 - 0.03 * np.abs(p[..., 0:1]))  # wall
    floor_col = np.array([120, 125, 130], np.float32) * (0.92 + 0.08 * tiles)
    img = np.where(floor[..., None], floor_col * (1 - 0.04 * np.minimum(np.nan_to_num(p[..., 2:3]), 5)), img)
    skirting = (~floor) & (p[..., 1] < floor_y + 0.1)
    img[skirting] = (180, 185, 190)
    return np.clip(img, 0, 255).astype(np.uint8)


@lru_cache(maxsize=64)
def _face_texture(marker_id: int | None, w: int, h: int, side: int) -> np.ndarray:
    """A face's printed look, w x h pixels: cardboard, and where a marker sits the white
    sheet with the black marker (`side` pixels) centred on it, one marker cell of margin."""
    tex = np.empty((h, w, 3), np.uint8)
    tex[:] = _CARDBOARD.astype(np.uint8)
    if marker_id is not None:
        sheet = min(int(round(side * 8 / 6)), w, h)
        y0, x0 = (h - sheet) // 2, (w - sheet) // 2
        tex[y0:y0 + sheet, x0:x0 + sheet] = 250
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
        img = cv2.aruco.generateImageMarker(dictionary, int(marker_id), side, borderBits=1)
        y0, x0 = (h - side) // 2, (w - side) // 2
        tex[y0:y0 + side, x0:x0 + side] = np.where(img[..., None] > 127, 250, 15).astype(np.uint8)
    return tex


def _draw_box(img, camera, obj: ObjectDescription, centre, rotation, light: Lighting) -> None:
    """The box's faces that face the camera, far ones first, each textured by a homography."""
    lens = camera.colour_to_camera[:3, 3]
    half = 0.5 * np.array(obj.size)
    faces = []
    for face in ("front", "back", "left", "right", "top", "bottom"):
        c, n, r, d = obj.face_frame(face)
        wc = centre + rotation @ c
        wn = rotation @ n
        if np.dot(wn, lens - wc) <= 0:
            continue
        ext_r, ext_d = float(np.abs(r) @ half), float(np.abs(d) @ half)
        corners = np.array([c - ext_r * r - ext_d * d, c + ext_r * r - ext_d * d,
                            c + ext_r * r + ext_d * d, c - ext_r * r + ext_d * d])
        world = centre + corners @ rotation.T
        uv, z = camera.project(world)
        if (z <= 0.05).any():
            continue
        shade = 0.45 + 0.55 * max(0.0, float(wn @ _LIGHT_DIR))
        faces.append((float(z.mean()), face, uv, ext_r, ext_d, shade))
    for _, face, uv, ext_r, ext_d, shade in sorted(faces, key=lambda f: -f[0]):
        span = float(max(np.linalg.norm(uv[1] - uv[0]), np.linalg.norm(uv[3] - uv[0])))
        # The texture a little finer than it appears, so edges land where they belong.
        w = int(np.clip(2 ** np.ceil(np.log2(max(span, 8) * 2)), 32, 2048))
        per_m = w / (2 * ext_r)
        tex = _face_texture(obj.markers.get(face), w, max(8, int(round(2 * ext_d * per_m))),
                            max(6, int(round(obj.marker_size * per_m))))
        _paste(img, tex, uv, shade * light.gain * np.array(light.cast))


PIXEL_SAMPLES = 4  # per pixel side, where the box's marked faces are drawn (_paste)


def _paste(img, tex, quad, gain) -> None:
    x0, y0 = np.floor(quad.min(0)).astype(int)
    x1, y1 = np.ceil(quad.max(0)).astype(int) + 1
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, img.shape[1]), min(y1, img.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    h, w = tex.shape[:2]
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32) - 0.5
    H = cv2.getPerspectiveTransform(src, (quad - [x0, y0]).astype(np.float32))
    size = (x1 - x0, y1 - y0)
    # A sensor's pixel averages the light over its area: the texture is warped at PIXEL_SAMPLES
    # x PIXEL_SAMPLES points per pixel and each block averaged (sampling it at one point per
    # pixel left edges under half a pixel wide, and where an edge fell within a pixel was lost).
    # Hi-res pixel j of block k sits at k + (j - (n - 1) / 2) / n in the frame's pixels.
    n = PIXEL_SAMPLES
    up = np.array([[n, 0, (n - 1) / 2], [0, n, (n - 1) / 2], [0, 0, 1]], np.float64)
    fine = (size[0] * n, size[1] * n)
    warped = cv2.resize(cv2.warpPerspective(tex, up @ H, fine, flags=cv2.INTER_LINEAR), size,
                        interpolation=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full((h, w), 255, np.uint8), up @ H, fine, flags=cv2.INTER_LINEAR)
    a = (cv2.resize(mask.astype(np.float32) / 255, size, interpolation=cv2.INTER_AREA))[..., None]
    roi = img[y0:y1, x0:x1].astype(np.float32)
    img[y0:y1, x0:x1] = np.clip(roi * (1 - a) + warped.astype(np.float32) * gain * a, 0, 255).astype(np.uint8)


def _limbs(camera, joints, light: Lighting):
    """(depth, draw) pairs for the actor's limbs and head."""
    uv, z = camera.project(joints)
    names = {i: n for n, i in JOINT.items()}
    lens = camera.colour_to_camera[:3, 3]
    out = []
    for child, parent in BONES:
        name = names[child]
        if z[child] <= 0.1 or z[parent] <= 0.1:
            continue
        part = "skin" if name in _SKIN else "trousers" if name in _TROUSERS else "shirt"
        radius = _LIMB_RADIUS_M.get(name, 0.03)
        depth = float((z[child] + z[parent]) / 2)
        thick = max(1, int(round(2 * radius * camera.fx / depth)))
        # Nearer parts a little brighter: enough shading to read depth order.
        colour = np.array(_LIMB_COLOURS[part]) * light.gain * np.array(light.cast) * (1.15 - 0.1 * depth)
        out.append((depth, ("line", uv[child], uv[parent], thick, colour)))
    head = JOINT["Head"]
    if z[head] > 0.1:
        r = int(round(_HEAD_RADIUS_M * camera.fx / z[head]))
        colour = np.array(_LIMB_COLOURS["skin"]) * light.gain * np.array(light.cast)
        out.append((float(np.linalg.norm(joints[head] - lens)), ("head", uv[head], r, colour)))
    return out


def _blur(img, camera, centre, velocity, obj, exposure_s) -> None:
    """Motion blur over the box's region: a line kernel as long as the box moves in pixels
    during the exposure."""
    a, _ = camera.project(centre)
    b, _ = camera.project(centre + velocity * exposure_s)
    step = b - a
    length = float(np.hypot(*step))
    if length < 1.0:
        return
    k = int(np.ceil(length)) | 1
    kernel = np.zeros((k, k), np.float32)
    c = k // 2
    d = step / length * (k - 1) / 2
    cv2.line(kernel, (int(round(c - d[0])), int(round(c - d[1]))),
             (int(round(c + d[0])), int(round(c + d[1]))), 1.0, 1)
    kernel /= kernel.sum()
    r_px = obj.half_diagonal * camera.fx / max(float(camera.to_colour(centre)[2]), 0.2) + k
    x0, y0 = (np.maximum(a - r_px, 0)).astype(int)
    x1, y1 = np.minimum(a + r_px, [camera.width, camera.height]).astype(int)
    if x1 > x0 and y1 > y0:
        img[y0:y1, x0:x1] = cv2.filter2D(img[y0:y1, x0:x1], -1, kernel)


def render_colour(camera: CameraModel, joints: np.ndarray, object_pose, obj: ObjectDescription,
                  rng: np.random.Generator, frame_index: int, lighting: Lighting,
                  floor_y: float = -0.8) -> np.ndarray:
    """One colour frame (H, W, 3) uint8 BGR at the camera's full resolution.

    camera: the colour camera (KINECT_V2_COLOUR for the sim); joints: (25, 3) the true pose,
    skeleton camera space, metres; object_pose: (centre (3,), rotation (3, 3) box frame ->
    camera space, velocity (3,) m/s) for this frame (from `object_track`), or None when the
    box is not in the scene; obj: the session's object description; rng: the take's
    generator (noise is drawn from it, so a seed gives the same frames); frame_index: the
    frame's index in the take (kept for the caller's bookkeeping and error messages);
    lighting: this frame's light (from `lighting_over`); floor_y: the floor's height in
    skeleton camera space (the sensor's height below zero).

    The frame has been through JPEG at quality 90, as the stored frames are.
    """
    if joints.shape != (25, 3) or not np.isfinite(joints).all():
        raise ValueError(f"frame {frame_index}: joints must be 25 finite 3D points")
    gain = lighting.gain * np.array(lighting.cast)
    img = cv2.multiply(_background(camera, float(floor_y)), (*gain, 0.0))
    items = _limbs(camera, np.asarray(joints, float), lighting)
    if object_pose is not None:
        centre, rotation = np.asarray(object_pose[0], float), np.asarray(object_pose[1], float)
        lens = camera.colour_to_camera[:3, 3]
        items.append((float(np.linalg.norm(centre - lens)), ("box", centre, rotation)))
    for _, item in sorted(items, key=lambda it: -it[0]):
        if item[0] == "line":
            _, a, b, thick, colour = item
            cv2.line(img, _pt(a), _pt(b), _bgr(colour), thick, cv2.LINE_AA)
        elif item[0] == "head":
            _, centre_px, r, colour = item
            cv2.circle(img, _pt(centre_px), max(r, 1), _bgr(colour), -1, cv2.LINE_AA)
        else:
            _draw_box(img, camera, obj, item[1], item[2], lighting)
    if object_pose is not None and len(object_pose) > 2 and object_pose[2] is not None:
        _blur(img, camera, np.asarray(object_pose[0], float), np.asarray(object_pose[2], float),
              obj, lighting.exposure_s)
    noise = np.empty(img.shape, np.int16)
    cv2.setRNGSeed(int(rng.integers(0, 2 ** 31 - 1)))
    cv2.randn(noise, 0, lighting.noise)
    img = cv2.add(img.astype(np.int16), noise, dtype=cv2.CV_8U)
    ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return cv2.imdecode(jpeg, cv2.IMREAD_COLOR)


def _pt(p) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def _bgr(colour) -> tuple[int, int, int]:
    return tuple(int(v) for v in np.clip(colour, 0, 255))


class TakeRenderer:
    """The renderer `sim --colour` calls once per frame, `renderer(joints, camera=, truth=,
    frame=)` -> (H, W, 3) uint8 BGR: the take's box track and lighting are set up from its
    truth on its first frame (object_pick/object_place, grip offset, yaws, hands), the camera
    is the take's recorded colour camera model (a dict, as in its metadata), and the noise of
    frame i comes from a generator of (seed, take, i), so a seed renders the same frames."""

    def __init__(self, obj: ObjectDescription | None = None, seed: int = 0):
        self.obj = obj or ObjectDescription()
        self.seed = int(seed)
        self._truth = None

    def _start(self, camera: dict, truth: dict) -> None:
        pos = np.asarray(truth["positions"], float)
        ts = np.asarray(truth["timestamps"])
        times = (ts - ts[0]) / 1e7
        self._track = object_track(pos, times, str(truth["hands"]), int(truth["pick_frame"]),
                                   int(truth["place_frame"]), np.asarray(truth["object_offset"], float),
                                   tuple(float(v) for v in truth["object_yaw"]))
        self._key = [self.seed, int(ts[0]) % (2 ** 31)]
        self._light = lighting_over(np.random.default_rng(self._key), len(pos))
        self._camera = CameraModel.from_metadata(camera, "simulated colour camera")
        self._truth = truth

    def __call__(self, joints, camera: dict, truth: dict, frame: int) -> np.ndarray:
        if self._truth is not truth:
            self._start(camera, truth)
        t = self._track
        rng = np.random.default_rng([*self._key, int(frame)])
        return render_colour(self._camera, np.asarray(joints, float),
                             (t.centres[frame], t.rotations[frame], t.velocities[frame]),
                             self.obj, rng, int(frame), self._light[frame])
