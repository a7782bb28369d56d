"""`reach build-dataset`: labelled takes of one or more sessions -> DATASET/ (takes.parquet,
manifest.json, README.md; docs/reference/dataset-format.md describes each).

Per take: the actor's joints are cleaned (clean.py), trimmed to the labelled action segment,
resampled on their timestamps to `frames` frames and moved to the body frame. Over the
training split: the shape (mean bone lengths), a reference pose (mean frame-0 bone directions),
the relative representation, positions retargeted to the shape, normalisation statistics and
the goal range. The dataset's goals are the retargeted hands at the labelled frames, so every
take reaches its own goals exactly.

Output folder: the build happens in a hidden temporary folder beside DATASET (`.DATASET.building-*`,
holding a marker file while it is incomplete) and is renamed into place only when complete.
Nothing is deleted that this module cannot prove it wrote: an existing DATASET is replaced only
if it is provably an earlier build (its manifest, kind reach-dataset, lists every other file in
the folder with its sha256, each file matches, and nothing else is there); any other folder is
refused. --out may not be, lie inside or contain an input session. A rebuild moves the earlier
build aside (`.DATASET.old-*`) before renaming the new one in; a build that finds such folders
left by a crash restores the earlier build or removes what it can prove it wrote, and says so.
The replacement is serialised by a lock file beside DATASET (`.DATASET.lock`), which stays.
"""

from __future__ import annotations

import ctypes
import json
import logging
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from reach import __version__
from reach.capture.clean import CleanConfig, UnusableTake, clean_track
from reach.capture.session import Session
from reach.capture.takefile import read_take
from reach.core.bodyframe import BodyFrame
from reach.core.checks import ValueRangeError, finite_number, position
from reach.core.errors import InputFormatError, ReachError, SessionError, TakeDamagedError
from reach.core.fileio import atomic_write_json, atomic_write_text, read_json_object, sha256_file
from reach.core.geometry import unit_and_length
from reach.core.locking import locked
from reach.core.outcome import Outcome
from reach.core.outputs import refuse_overlap
from reach.core.progress import NULL_PROGRESS, Progress
from reach.core.skeleton import JOINT_NAMES, N_JOINTS, PARENTS, hand_point, mirror_index
from reach.dataset.card import dataset_card
from reach.dataset.manifest import MANIFEST_KIND, SCHEMA_VERSION, SOURCE_FPS, Manifest, Normalisation
from reach.dataset.representation import a_to_r, r_to_a, reference_rotations
from reach.dataset.segment import segment_and_resample
from reach.label.propose import AutoConfig, choose_hands
from reach.label.store import Label, LabelStore

log = logging.getLogger(__name__)

# The most frames per take: 1024 is 34 s at 30 Hz, several times the longest reach-and-place
# action; more would only repeat interpolated samples (12 takes at 100000 frames were 925 MB).
MAX_FRAMES = 1024
# The file that marks a `.DATASET.building-*` folder as this module's until it is complete.
BUILDING_MARKER = ".reach-dataset-building"
FRAME_SENTENCE = (
    "Body frame, metres: the root joint (SpineBase) is at the origin at frame 0; +Y is up, "
    "levelled with the sensor's floor clip plane when the take has one (else the sensor's own "
    "+Y); +X and +Z keep the sensor's horizontal directions (+X to the sensor's left, +Z away "
    "from the sensor), so an actor facing the sensor faces -Z. floor_y is the floor's height "
    "in this frame for each take."
)


@dataclass(frozen=True)
class BuildOptions:
    frames: int = 32
    val_fraction: float = 0.1
    seed: int = 0
    strict: bool = False
    mirror: bool = False
    clean: CleanConfig = field(default_factory=CleanConfig)
    test_fraction: float = 0.1

    def check(self) -> None:
        """Refuse options no build can use. A --frames above what the takes hold is not an
        error: build_dataset lowers it (see MAX_FRAMES and frames_bound) and warns."""
        if isinstance(self.frames, bool) or not isinstance(self.frames, int) \
                or self.frames < 8 or self.frames % 8:
            raise ReachError(f"--frames must be a positive multiple of 8 (the generator halves time "
                             f"three times), got {self.frames}")
        fraction = finite_number(self.val_fraction, "--val-fraction", low=0)
        if fraction >= 1:
            raise ValueRangeError(f"--val-fraction must be in [0, 1), got {self.val_fraction}")
        test = finite_number(self.test_fraction, "--test-fraction", low=0)
        if fraction + test >= 1:
            raise ValueRangeError(f"--val-fraction + --test-fraction must be below 1, got "
                                  f"{self.val_fraction} + {self.test_fraction}")


@dataclass
class PreparedTake:
    """One take, cleaned, trimmed, resampled and in the body frame (before the dataset shape)."""

    session: str
    take: str
    positions_raw: np.ndarray  # (frames, 25, 3) float64
    pick_raw: np.ndarray  # (3,) labelled goals, body frame
    place_raw: np.ndarray
    pick_frame: int
    place_frame: int
    hands: str
    floor_y: float
    duration_s: float
    source_frames: int
    inferred_fraction: float
    recovered: bool
    label_source: str
    counts: dict
    mirrored: bool = False

    @property
    def key(self) -> tuple[str, str]:
        return self.session, self.take

    @property
    def take_id(self) -> str:
        return f"{self.session}/{self.take}" + ("-mirror" if self.mirrored else "")


@dataclass
class BuildResult:
    outcome: Outcome  # COMPLETE all used, PARTIAL some left out, NOTHING nothing written
    out: Path | None
    used: list[str]
    left_out: list[dict]
    manifest: dict | None = None
    message: str = ""


# --- per take ------------------------------------------------------------------------------
def prepare_take(take, label: Label, session: str, options: BuildOptions) -> PreparedTake:
    """Clean, trim, resample and move one labelled take to the body frame.

    Raises UnusableTake with the reason when the take cannot be used.
    """
    n = take.n_frames
    if n < 2:
        raise UnusableTake("fewer than 2 frames recorded")
    pf, qf = label.pick_frame, label.place_frame
    if not 0 <= pf < qf < n:
        raise UnusableTake(f"label frames {pf}, {qf} do not fit the take's {n} frames "
                           "(need pick < place)")
    track = clean_track(take, config=options.clean)
    times = take.times_s
    if np.any(np.diff(times) <= 0):
        raise UnusableTake("timestamps do not increase")
    positions, seg = segment_and_resample(times, track.positions, pf, qf, label.segment, options.frames)

    frame = BodyFrame.of(take, positions[0, 0])
    body = frame.to_body(positions)

    if label.hands:
        hands = label.hands
    else:
        hands, _ = choose_hands(track, take.times_s, AutoConfig(clean=options.clean))
    pick_raw = frame.to_body(label.pick) if label.pick else hand_point(frame.to_body(track.positions[pf]), hands)
    place_raw = frame.to_body(label.place) if label.place else hand_point(frame.to_body(track.positions[qf]), hands)
    floor_y = frame.floor_y(body)
    pick_r, place_r = seg.resampled_frame(pf), seg.resampled_frame(qf)
    if place_r == pick_r:
        raise UnusableTake("pick and place fall on the same resampled frame")
    return PreparedTake(
        session=session, take=label.take, positions_raw=body,
        pick_raw=pick_raw, place_raw=place_raw, pick_frame=pick_r, place_frame=place_r,
        hands=hands, floor_y=float(floor_y), duration_s=seg.span_s,
        source_frames=seg.source_frames,
        inferred_fraction=float(track.inferred[seg.rows].mean()),
        recovered=take.status == "recovered", label_source=label.status,
        counts=track.counts,
    )


_MIRROR = mirror_index()
_MIRROR_HANDS = {"left": "right", "right": "left", "both": "both"}


def mirrored(p: PreparedTake) -> PreparedTake:
    """The take's left-right mirror image: joints exchanged, X negated."""
    flip = np.array([-1.0, 1.0, 1.0])
    return PreparedTake(**{
        **p.__dict__,
        "positions_raw": p.positions_raw[:, _MIRROR] * flip,
        "pick_raw": p.pick_raw * flip, "place_raw": p.place_raw * flip,
        "hands": _MIRROR_HANDS[p.hands], "mirrored": True,
    })


# --- over the dataset ----------------------------------------------------------------------
def split_takes(keys: list[tuple[str, str]], val_fraction: float, seed: int,
                test_fraction: float = 0.0) -> dict[tuple[str, str], str]:
    """The held-out keys and their split ("val" or "test"): a seeded choice of whole takes
    (mirror images follow their take, since they share its key). Every key not returned is
    training. Each held-out split asked for gets at least one take while one take is left to
    train on; test takes are drawn first, from the same permutation, so a dataset built with
    --test-fraction 0 keeps the validation takes an earlier build chose."""
    keys = sorted(keys)

    def count(fraction: float, room: int) -> int:
        n = int(round(fraction * len(keys)))
        if fraction > 0 and room >= 2:
            n = max(n, 1)
        return max(min(n, room - 1), 0)

    order = np.random.default_rng(seed).permutation(len(keys))
    n_val = count(val_fraction, len(keys))
    n_test = count(test_fraction, len(keys) - n_val)
    chosen = {keys[i]: "val" for i in order[:n_val]}
    chosen |= {keys[i]: "test" for i in order[n_val:n_val + n_test]}
    return chosen


def dataset_shape(train_positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean bone lengths (25,) over training takes and frames, and reference directions
    (25, 3): the mean frame-0 bone directions (unit; the root's is +Z)."""
    parents = np.array([max(p, 0) for p in PARENTS])
    bones = train_positions - train_positions[..., parents, :]
    lengths = np.linalg.norm(bones, axis=-1).mean(axis=(0, 1))
    lengths[0] = 0.0
    dirs, _ = unit_and_length(bones[:, 0])
    ref, norm = unit_and_length(dirs.mean(axis=0))
    ref[(norm < 1e-6) | (np.arange(N_JOINTS) == 0)] = (0.0, 0.0, 1.0)
    return lengths, ref


def to_relative(positions: np.ndarray, rotations: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """aToR with exactly unit bone directions; a degenerate (zero-length) bone takes the
    reference direction, which is +z in its own frame."""
    rel = a_to_r(positions, rotations)
    dirs, norm = unit_and_length(rel[..., 1:, :])
    dirs[norm < 1e-6] = (0.0, 0.0, 1.0)
    rel[..., 1:, :] = dirs
    return rel


def channel_stats(x: np.ndarray) -> dict:
    flat = x.reshape(-1, N_JOINTS * 3)
    return {"mean": [float(v) for v in flat.mean(axis=0)],
            "std": [float(v) for v in np.maximum(flat.std(axis=0), 1e-6)]}


def goal_range(goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-coordinate min and max (6,), widened to at least 1 mm so scaling stays finite."""
    lo, hi = goals.min(axis=0), goals.max(axis=0)
    narrow = hi - lo < 1e-3
    mid = 0.5 * (lo + hi)
    lo = np.where(narrow, mid - 5e-4, lo)
    hi = np.where(narrow, mid + 5e-4, hi)
    return lo, hi


# --- the build -----------------------------------------------------------------------------
def _gather(sessions: list[Session], options: BuildOptions, progress: Progress):
    prepared, left_out, inputs = [], [], []
    cleaning = {"frames": 0, "absent_frames": 0, "not_tracked_filled": 0, "inferred_kept": 0,
                "swapped_frames_repaired": 0, "jumps_repaired": 0}
    work = []
    for s in sessions:
        labels = LabelStore(s.root).load()
        rejected_at_capture = s.info.get("takes_rejected", {})
        for path in s.take_paths():
            work.append((s, path, labels.get(path.stem, Label(path.stem)),
                         rejected_at_capture.get(path.stem)))
    progress.start(len(work), "Building", "takes")
    for s, path, label, capture_rejection in work:
        entry = {"session": s.name, "take": path.stem}
        reason = None
        try:
            take = read_take(path)  # verifies the sidecar's sha256 and keeps the digest
            entry["status"], entry["sha256"] = take.status, take.sha256
        except TakeDamagedError as exc:
            entry["status"] = "damaged"
            entry["sha256"] = sha256_file(path) if path.is_file() else None
            reason = f"damaged beyond recovery ({str(exc).split(': ', 1)[-1]})"
        if reason is None:
            if capture_rejection is not None:
                reason = f"rejected at capture: {capture_rejection}"
            elif label.status == "rejected":
                reason = f"label rejected: {label.reason or 'no reason given'}"
            elif label.status == "unlabeled":
                reason = "unlabeled"
            elif not label.usable:
                reason = f"label ({label.status}) has no pick and place frames"
            else:
                reason = _goal_problem(label)
        if reason is None:
            try:
                p = prepare_take(take, label, s.name, options)
                prepared.append(p)
                for k in cleaning:
                    cleaning[k] += p.counts.get(k, 0)
            except UnusableTake as exc:
                reason = str(exc)
        entry["used"] = reason is None
        inputs.append(entry)
        if reason is not None:
            left_out.append({"take": path.stem, "session": s.name, "reason": reason})
        progress.advance(1)
    progress.done()
    return prepared, left_out, inputs, cleaning


def _goal_problem(label: Label) -> str | None:
    """Why the label's goals cannot be used (a NaN, an infinity or a point beyond
    MAX_POSITION_M in labels.csv), or None."""
    for name, goal in (("pick", label.pick), ("place", label.place)):
        if goal is not None:
            try:
                position(goal, f"label {name} goal")
            except ValueRangeError as exc:
                return str(exc)
    return None


def frames_bound(prepared: list[PreparedTake]) -> int:
    """The most frames per take worth resampling to: the longest action segment's source
    frames rounded up to a multiple of 8 (more only interpolates between the same samples),
    and never above MAX_FRAMES."""
    longest = max(p.source_frames for p in prepared)
    return min(MAX_FRAMES, max(8, -(-longest // 8) * 8))


def build_dataset(session_paths, out, options: BuildOptions = BuildOptions(),
                  progress: Progress = NULL_PROGRESS) -> BuildResult:
    """Build DATASET `out` from the sessions. Writes nothing when the result's outcome is
    NOTHING. `progress` counts the takes read; each warning (a lowered --frames, a folder
    restored or removed after a crash) goes to this module's logger as it happens."""
    note = log.warning

    options.check()
    out = Path(out)
    for p in session_paths:
        check_session_numbers(p)
    sessions = [Session.open(p) for p in session_paths]
    names = [s.name for s in sessions]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise SessionError(f"sessions must have distinct folder names (take ids are "
                           f"SESSION/TAKE), {', '.join(dup)} given twice")
    sessions.sort(key=lambda s: s.name)
    check_out_is_not_input(out, [s.root for s in sessions])
    recover_interrupted(out, note)
    _check_out(out)
    requested = options.frames
    if options.frames > MAX_FRAMES:
        options = replace(options, frames=MAX_FRAMES)
    prepared, left_out, inputs, cleaning = _gather(sessions, options, progress)
    if prepared and options.frames > frames_bound(prepared):
        # Prepared again at the bound: resampling the resampled frames would blur them.
        options = replace(options, frames=frames_bound(prepared))
        prepared, left_out, inputs, cleaning = _gather(sessions, options, NULL_PROGRESS)
    if options.frames != requested:
        note(f"--frames {requested} is more than the takes hold (the longest action segment "
             f"has {max(p.source_frames for p in prepared) if prepared else 0} frames; at most "
             f"{MAX_FRAMES}); using {options.frames}")

    if not prepared:
        return BuildResult(Outcome.NOTHING, None, [], left_out, message="no usable takes")
    if options.strict and left_out:
        return BuildResult(Outcome.NOTHING, None, [], left_out,
                           message=f"--strict: {len(left_out)} take(s) left out, nothing written")

    held_out = split_takes([p.key for p in prepared], options.val_fraction, options.seed,
                           options.test_fraction)
    takes = sorted(prepared + ([mirrored(p) for p in prepared] if options.mirror else []),
                   key=lambda p: (p.session, p.take, p.mirrored))
    split = np.array([held_out.get(p.key, "train") for p in takes])
    train = split == "train"
    raw = np.stack([p.positions_raw for p in takes])
    lengths, reference = dataset_shape(raw[train])
    rotations = reference_rotations(reference)
    relative = to_relative(raw, rotations, reference)
    positions = r_to_a(relative, lengths, rotations)

    hands = [p.hands for p in takes]
    idx = np.arange(len(takes))
    pick_f = np.array([p.pick_frame for p in takes])
    place_f = np.array([p.place_frame for p in takes])
    pick = np.stack([hand_point(positions[i, pick_f[i]], hands[i]) for i in idx])
    place = np.stack([hand_point(positions[i, place_f[i]], hands[i]) for i in idx])
    goals = np.concatenate([pick, place], axis=1)
    goal_min, goal_max = goal_range(goals[train])
    durations = np.array([p.duration_s for p in takes])

    options_record = {"frames": options.frames, "val_fraction": options.val_fraction,
                      "test_fraction": options.test_fraction,
                      "seed": options.seed, "strict": options.strict, "mirror": options.mirror,
                      "clean": asdict(options.clean)}
    if options.frames != requested:
        options_record["frames_requested"] = requested
    manifest = Manifest(
        kind=MANIFEST_KIND, schema_version=SCHEMA_VERSION, reach_version=__version__,
        frames=options.frames, source_fps=SOURCE_FPS, joint_names=JOINT_NAMES, parents=PARENTS,
        bone_lengths=np.asarray(lengths, np.float64), reference_directions=np.asarray(reference, np.float64),
        reference_rotations=np.asarray(rotations, np.float64), frame=FRAME_SENTENCE, units="metres",
        normalisation=_normalisation(channel_stats(relative[train]), channel_stats(positions[train])),
        goal_min=np.asarray(goal_min, np.float64), goal_max=np.asarray(goal_max, np.float64),
        mean_duration_s=float(durations[train].mean()),
        splits={name: int((split == name).sum()) for name in ("train", "val", "test")},
        mirrored_takes=int(sum(p.mirrored for p in takes)),
        sessions=[_session_summary(s) for s in sessions], inputs=inputs, left_out=left_out,
        cleaning=cleaning, seed=options.seed, options=options_record)
    table = _takes_table(takes, split, pick, place, positions, relative)
    manifest = _write(out, table, manifest, takes, note)
    used = sorted({f"{p.session}/{p.take}" for p in takes})
    return BuildResult(Outcome.PARTIAL if left_out else Outcome.COMPLETE, out, used, left_out, manifest.to_json())


def _normalisation(relative: dict, positions: dict) -> Normalisation:
    return Normalisation(*(np.asarray(stats[k], np.float64) for stats in (relative, positions)
                           for k in ("mean", "std")))


def _session_summary(s: Session) -> dict:
    info = s.info
    consent = info.get("consent") or {}
    return {"name": s.name, "subject": info.get("subject"), "operator": info.get("operator"),
            "sensor": info.get("sensor"), "created": info.get("created"),
            "consent_recorded": consent.get("recorded"), "video": _session_video(s, info)}


def _session_video(s: Session, info: dict) -> dict:
    """Whether a session held colour video, for the card. The dataset never holds any: only
    the skeleton streams (take_paths) are read, so colour streams are never copied."""
    held = len(list(s.takes_dir.glob("*.colour.arrows"))) if s.takes_dir.is_dir() else 0
    stripped = sum(len(e.get("takes", [])) for e in info.get("colour_stripped", []) if isinstance(e, dict))
    return {"colour_takes": held, "colour_takes_stripped": stripped,
            "video_consent_recorded": bool((info.get("consent") or {}).get("consent_video"))}


def _takes_table(takes, split, pick, place, positions, relative):
    import pyarrow as pa

    def vectors(values: np.ndarray):
        flat = np.ascontiguousarray(values, dtype=np.float32).reshape(len(values), -1)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()), flat.shape[1])

    raw = np.stack([p.positions_raw for p in takes])
    columns = {
        "take_id": pa.array([p.take_id for p in takes], pa.string()),
        "session": pa.array([p.session for p in takes], pa.string()),
        "split": pa.array(split.tolist(), pa.string()),
        "mirrored": pa.array([p.mirrored for p in takes], pa.bool_()),
        "label_source": pa.array([p.label_source for p in takes], pa.string()),
        "pick": vectors(pick),
        "place": vectors(place),
        "pick_raw": vectors(np.stack([p.pick_raw for p in takes])),
        "place_raw": vectors(np.stack([p.place_raw for p in takes])),
        "pick_frame": pa.array([p.pick_frame for p in takes], pa.int32()),
        "place_frame": pa.array([p.place_frame for p in takes], pa.int32()),
        "hands": pa.array([p.hands for p in takes], pa.string()),
        "floor_y": pa.array([p.floor_y for p in takes], pa.float32()),
        "duration_s": pa.array([p.duration_s for p in takes], pa.float32()),
        "source_frames": pa.array([p.source_frames for p in takes], pa.int32()),
        "inferred_fraction": pa.array([p.inferred_fraction for p in takes], pa.float32()),
        "recovered": pa.array([p.recovered for p in takes], pa.bool_()),
        "positions_raw": vectors(raw),
        "positions": vectors(positions),
        "relative": vectors(relative),
    }
    return pa.Table.from_arrays(list(columns.values()), names=list(columns))


# --- inputs and the output folder ---------------------------------------------------------
def _non_finite_field(value, where: str = "") -> str | None:
    """The dotted path of the first NaN or infinity in a parsed JSON value, or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return where or "(top level)"
    items = value.items() if isinstance(value, dict) else \
        enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = _non_finite_field(item, f"{where}.{key}" if where else str(key))
        if found:
            return found
    return None


def check_session_numbers(session_root) -> None:
    """Refuse a session.json holding NaN or Infinity (Python's json reads them; they are not
    JSON and would be copied into manifest.json), naming the file and the field. Files that
    cannot be read or parsed are left to Session.open, which reports them."""
    path = Path(session_root) / "session.json"
    try:
        info = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, ValueError):
        return
    field_path = _non_finite_field(info)
    if field_path:
        raise InputFormatError(path, field_path, "is not a finite number (NaN or Infinity "
                               "is not JSON); fix the session file")


def check_out_is_not_input(out: Path, session_roots) -> None:
    """Refuse an --out that is, lies inside or contains an input session (links resolved):
    replacing it would delete the input."""

    refuse_overlap([("--out", Path(out))], [("the input session", Path(r)) for r in session_roots],
                   replaced=True)


def _check_out(out: Path) -> None:
    """Refuse an existing `out` that is not an empty folder or a provable earlier build."""
    if out.is_symlink():
        raise ReachError(f"{out}: is a symbolic link; not replacing it (choose another --out)")
    if not out.exists():
        return
    if not out.is_dir():
        raise ReachError(f"{out}: exists and is not a folder; not overwriting it")
    if not any(out.iterdir()):
        return
    why = why_not_a_build(out)
    if why:
        raise ReachError(f"{out}: not a dataset this command built ({why}); not replacing it "
                         "(choose another --out)")


def why_not_a_build(path) -> str | None:
    """None when `path` is provably a build this module wrote: manifest.json (kind
    reach-dataset, strict JSON) lists every other file in the folder under "outputs" with its
    sha256, each is a regular file with that hash, and nothing else is there. Otherwise the
    reason, for the refusal message."""
    path = Path(path)
    manifest_path = path / "manifest.json"
    if not manifest_path.is_file() or manifest_path.is_symlink():
        return "it has no manifest.json"
    try:
        manifest = read_json_object(manifest_path)
    except ReachError as exc:
        return f"its manifest.json is unreadable: {exc}"
    if manifest.get("kind") != MANIFEST_KIND:
        return f"its manifest.json is not of kind {MANIFEST_KIND}"
    outputs = manifest.get("outputs")
    if not isinstance(outputs, dict) or not outputs:
        return "its manifest.json lists no output files with their sha256"
    for name, digest in outputs.items():
        if (not isinstance(name, str) or name in ("", ".", "..", "manifest.json")
                or "/" in name or "\\" in name or not isinstance(digest, str) or len(digest) != 64):
            return f"its manifest.json lists an output that is not a name and sha256 ({name!r})"
    present = set(os.listdir(path)) - {"manifest.json"}
    extra = sorted(present - set(outputs))
    if extra:
        shown = ", ".join(extra[:3]) + (f" and {len(extra) - 3} more" if len(extra) > 3 else "")
        return f"it holds {shown}, which the build did not write"
    for name, digest in sorted(outputs.items()):
        f = path / name
        if name not in present:
            return f"{name}, listed in its manifest, is missing"
        if f.is_symlink() or not f.is_file():
            return f"{name} is not a regular file"
        if sha256_file(f) != digest:
            return f"{name} has changed since the build (its sha256 differs from the manifest's)"
    return None


def _remove_build(path: Path) -> str | None:
    """Delete a folder that is provably a build (checked again here): its listed files, its
    manifest, then the folder, which os.rmdir removes only if empty. Returns why it was kept,
    or None when it was removed."""
    why = why_not_a_build(path)
    if why:
        return why
    names = list(read_json_object(path / "manifest.json")["outputs"]) + ["manifest.json"]
    for name in names:
        os.unlink(path / name)
    try:
        os.rmdir(path)
    except OSError:
        return "a file appeared in it while it was being removed"
    return None


def _is_partial_build(path: Path) -> bool:
    """A `.DATASET.building-*` folder this module made and had not finished (its marker)."""
    marker = path / BUILDING_MARKER
    if marker.is_symlink() or not marker.is_file():
        return False
    try:
        return read_json_object(marker).get("kind") == MANIFEST_KIND + "-building"
    except ReachError:
        return False


def _live_builder(path: Path) -> int | None:
    """The pid a partial build's marker names, when that process is still running: its build
    is under way (a slow disk), not interrupted, and its folder must stay."""
    try:
        pid = read_json_object(path / BUILDING_MARKER).get("pid")
    except ReachError:
        return None
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return None
    return pid if _process_alive(pid) else None


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True  # another thread of this process is building
    if os.name == "nt":  # os.kill(pid, 0) would end the process there
        handle = ctypes.windll.kernel32.OpenProcess(0x1000, False, pid)  # PROCESS_QUERY_LIMITED_INFORMATION
        if not handle:
            return False
        code = ctypes.c_ulong()
        ok = ctypes.windll.kernel32.GetExitCodeProcess(handle, ctypes.byref(code))
        ctypes.windll.kernel32.CloseHandle(handle)
        return bool(ok) and code.value == 259  # STILL_ACTIVE
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # alive, another user's
    except OSError:
        return False
    return True


def _strays(out: Path) -> tuple[list[Path], list[Path]]:
    """The `.DATASET.old-*` and `.DATASET.building-*` folders beside `out`, oldest first."""
    if not out.parent.is_dir():
        return [], []

    def found(kind):
        prefix = f".{out.name}.{kind}-"
        hits = [p for p in out.parent.iterdir()
                if p.name.startswith(prefix) and p.is_dir() and not p.is_symlink()]
        return sorted(hits, key=lambda p: p.stat().st_mtime)

    return found("old"), found("building")


def recover_interrupted(out: Path, note: Callable[[str], None]) -> None:
    """Mend what a build killed mid-way left beside `out`: with `out` absent (killed between
    the two renames of a rebuild) the newest earlier build moved aside is put back; other
    moved-aside builds and unfinished or unrenamed new builds are removed. Only folders
    provably written by this module are touched (a manifest that lists the folder's files, or
    the building marker); others are left and named."""
    old, building = _strays(out)
    if not old and not building:
        return
    with locked(out, what="being rebuilt"):
        old, building = _strays(out)
        if not out.exists() and not out.is_symlink():
            provable = [p for p in old if why_not_a_build(p) is None]
            if provable:
                os.rename(provable[-1], out)
                old.remove(provable[-1])
                note(f"restored {out} from {provable[-1].name}, left by a rebuild that was "
                     "interrupted")
        for p in old:
            why = _remove_build(p)
            note(f"removed {p}, an earlier build left by an interrupted rebuild" if why is None
                 else f"left {p} alone: not provably an earlier build ({why})")
        for p in building:
            if _is_partial_build(p):
                pid = _live_builder(p)
                if pid is not None:
                    note(f"left {p} alone: the build writing it (pid {pid}) is still running")
                    continue
                shutil.rmtree(p)
                note(f"removed {p}, left unfinished by an interrupted build")
                continue
            why = _remove_build(p)
            note(f"removed {p}, left by an interrupted build" if why is None
                 else f"left {p} alone: not provably made by a build ({why})")


def _crash_point(name: str) -> None:
    """Tests kill the build at an exact spot (REACH_TEST_CRASH_AT=NAME), as a power cut would."""
    if os.environ.get("REACH_TEST_CRASH_AT") == name:
        os._exit(70)


def _write(out: Path, table, manifest: Manifest, takes, note: Callable[[str], None]) -> Manifest:
    """The dataset folder at `out`; returns the manifest as written (with its outputs)."""
    import pyarrow.parquet as pq


    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.building-", dir=out.parent))
    try:
        marker = tmp / BUILDING_MARKER
        atomic_write_json(marker, {"kind": MANIFEST_KIND + "-building", "out": out.name,
                                   "pid": os.getpid()}, sync=False)
        parquet = tmp / "takes.parquet"
        # Fixed writer settings and no timestamps in the data: the same inputs give the same
        # bytes. pyarrow stamps only its own version ("created_by") into the file.
        pq.write_table(table, parquet, compression="zstd", compression_level=1,
                       use_dictionary=["take_id", "session", "split", "label_source", "hands"],
                       write_statistics=False, row_group_size=max(1, table.num_rows))
        atomic_write_text(tmp / "README.md", dataset_card(manifest.to_json(), takes))
        # Every file of the folder but the manifest itself, with its hash: what makes the
        # folder provably a build, and so replaceable by the next one.
        manifest = replace(manifest, outputs={"takes.parquet": sha256_file(parquet),
                                              "README.md": sha256_file(tmp / "README.md")})
        manifest.write(tmp)
        _crash_point("before-rename")
        with locked(out, what="being rebuilt"):
            # The marker goes only under the lock: a folder without it is provably a build,
            # which another build's recover_interrupted (under the same lock) would remove.
            os.unlink(marker)
            # The temporary files are private (mkstemp); a dataset is for sharing.
            for f in tmp.iterdir():
                os.chmod(f, 0o644)
            os.chmod(tmp, 0o755)
            _check_out(out)
            _replace_dir(tmp, out, note)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def _replace_dir(new: Path, out: Path, note: Callable[[str], None]) -> None:
    """Put folder `new` at `out`. A previous build there is moved aside first and removed
    after (only its own files): between the two renames `out` is briefly absent, never
    half-written, and a crash there is mended by the next build (recover_interrupted)."""
    if not out.exists():
        os.rename(new, out)
        return
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    os.rename(out, old)
    _crash_point("between-renames")
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old, out)
        raise
    if not any(old.iterdir()):
        os.rmdir(old)
        return
    why = _remove_build(old)
    if why:
        note(f"kept {old}: it changed while the new build was written ({why})")


