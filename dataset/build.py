"""`reach build-dataset`: labelled takes of one or more sessions -> DATASET/ (see
dataset_format in the docs: takes.parquet, manifest.json, README.md).

Per take: the actor's joints are cleaned (clean.py), trimmed to the labelled action segment,
resampled on their timestamps to `frames` frames and moved to the body frame. Over the
training split: the shape (mean bone lengths), a reference pose (mean frame-0 bone directions),
the relative representation, positions retargeted to the shape, normalisation statistics and
the goal range. The dataset's goals are the retargeted hands at the labelled frames, so every
take reaches its own goals exactly.

Output folder: the build happens in a hidden temporary folder beside DATASET and is renamed
into place only when complete. An existing DATASET is replaced only if it is a previous build
(it holds a manifest.json this module wrote); any other existing folder is refused.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..geometry import unit_and_length
from ..errors import ReachError, SessionError, TakeDamagedError
from ..fileio import atomic_write_json, atomic_write_text, sha256_file
from ..capture.session import Session
from ..capture.skeleton import FEET, JOINT_NAMES, N_JOINTS, PARENTS, mirror_index
from ..capture.skeleton import hand_point
from ..capture.takefile import read_take
from .clean import CleanConfig, UnusableTake, clean_track
from .labels import Label, LabelStore
from .representation import a_to_r, r_to_a, reference_rotations
from .segment import segment_and_resample

SCHEMA_VERSION = 1
SOURCE_FPS = 30
MANIFEST_KIND = "reach-dataset"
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

    def check(self) -> None:
        if self.frames < 8 or self.frames % 8:
            raise ReachError(f"--frames must be a multiple of 8 (the generator halves time "
                             f"three times), got {self.frames}")
        if not 0 <= self.val_fraction < 1:
            raise ReachError(f"--val-fraction must be in [0, 1), got {self.val_fraction}")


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
    exit_code: int  # 0 all used, 3 some left out, 1 nothing written
    out: Path | None
    used: list[str]
    left_out: list[dict]
    manifest: dict | None = None
    message: str = ""


# --- per take ------------------------------------------------------------------------------
def levelling_rotation(normal: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the floor's unit normal to +Y (no turn about the vertical)."""
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    y = np.array([0.0, 1.0, 0.0])
    v = np.cross(n, y)
    s, c = np.linalg.norm(v), float(n @ y)
    if s < 1e-12:
        return np.eye(3)
    k = v / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


def floor_plane(floor: np.ndarray) -> np.ndarray | None:
    """The take's floor clip plane (nx, ny, nz, w) as the median over frames, or None."""
    rows = floor[np.isfinite(floor).all(axis=1)]
    if not len(rows):
        return None
    plane = np.median(rows.astype(np.float64), axis=0)
    norm = np.linalg.norm(plane[:3])
    # A plane whose normal is not roughly up is a sensor glitch, not a floor.
    if norm < 1e-6 or plane[1] / norm < 0.7:
        return None
    return plane / norm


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

    plane = floor_plane(take.floor)
    rot = levelling_rotation(plane[:3]) if plane is not None else np.eye(3)
    levelled = positions @ rot.T
    origin = levelled[0, 0].copy()
    body = levelled - origin

    def to_body(goal):
        return rot @ np.asarray(goal, np.float64) - origin

    if label.hands:
        hands = label.hands
    else:
        from .autolabel import AutoConfig, choose_hands
        hands, _ = choose_hands(track, take.times_s, AutoConfig(clean=options.clean))
    pick_raw = to_body(label.pick) if label.pick else hand_point(
        (track.positions[pf] @ rot.T) - origin, hands)
    place_raw = to_body(label.place) if label.place else hand_point(
        (track.positions[qf] @ rot.T) - origin, hands)
    if plane is not None:
        floor_y = -plane[3] - origin[1]
    else:
        # No floor plane: the feet's low percentile, which sits a few cm above the floor.
        floor_y = float(np.percentile(body[:, list(FEET), 1], 5))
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
def split_takes(keys: list[tuple[str, str]], val_fraction: float, seed: int) -> set[tuple[str, str]]:
    """The validation keys: a seeded choice of whole takes (mirror images follow their take)."""
    keys = sorted(keys)
    n_val = int(round(val_fraction * len(keys)))
    if val_fraction > 0 and len(keys) >= 2:
        n_val = min(max(n_val, 1), len(keys) - 1)
    order = np.random.default_rng(seed).permutation(len(keys))
    return {keys[i] for i in order[:n_val]}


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
def _gather(sessions: list[Session], options: BuildOptions, progress: Callable | None):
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
    for s, path, label, capture_rejection in work:
        entry = {"session": s.name, "take": path.stem, "sha256": sha256_file(path)}
        reason = None
        try:
            take = read_take(path)
            entry["status"] = take.status
        except TakeDamagedError as exc:
            entry["status"] = "damaged"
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
        if progress:
            progress(1)
    return prepared, left_out, inputs, cleaning


def build_dataset(session_paths, out, options: BuildOptions = BuildOptions(),
                  progress: Callable[[int], None] | None = None) -> BuildResult:
    """Build DATASET `out` from the sessions. Writes nothing when the result's exit code is 1."""
    options.check()
    out = Path(out)
    sessions = [Session.open(p) for p in session_paths]
    names = [s.name for s in sessions]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise SessionError(f"sessions must have distinct folder names (take ids are "
                           f"SESSION/TAKE), {', '.join(dup)} given twice")
    sessions.sort(key=lambda s: s.name)
    _check_out(out)
    prepared, left_out, inputs, cleaning = _gather(sessions, options, progress)

    if not prepared:
        return BuildResult(1, None, [], left_out, message="no usable takes")
    if options.strict and left_out:
        return BuildResult(1, None, [], left_out,
                           message=f"--strict: {len(left_out)} take(s) left out, nothing written")

    val_keys = split_takes([p.key for p in prepared], options.val_fraction, options.seed)
    takes = sorted(prepared + ([mirrored(p) for p in prepared] if options.mirror else []),
                   key=lambda p: (p.session, p.take, p.mirrored))
    split = np.array(["val" if p.key in val_keys else "train" for p in takes])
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

    manifest = {
        "kind": MANIFEST_KIND,
        "schema_version": SCHEMA_VERSION,
        "reach_version": __version__,
        "frames": options.frames,
        "source_fps": SOURCE_FPS,
        "joint_names": list(JOINT_NAMES),
        "parents": list(PARENTS),
        "bone_lengths": [float(v) for v in lengths],
        "reference_directions": reference.tolist(),
        "reference_rotations": rotations.tolist(),
        "frame": FRAME_SENTENCE,
        "units": "metres",
        "normalisation": {"relative": channel_stats(relative[train]),
                          "positions": channel_stats(positions[train])},
        "goal_min": [float(v) for v in goal_min],
        "goal_max": [float(v) for v in goal_max],
        "mean_duration_s": float(durations[train].mean()),
        "splits": {"train": int(train.sum()), "val": int((~train).sum())},
        "mirrored_takes": int(sum(p.mirrored for p in takes)),
        "sessions": [_session_summary(s) for s in sessions],
        "inputs": inputs,
        "left_out": left_out,
        "cleaning": cleaning,
        "seed": options.seed,
        "options": {"frames": options.frames, "val_fraction": options.val_fraction,
                    "seed": options.seed, "strict": options.strict, "mirror": options.mirror,
                    "clean": asdict(options.clean)},
    }
    table = _takes_table(takes, split, pick, place, positions, relative)
    _write(out, table, manifest, takes)
    used = sorted({f"{p.session}/{p.take}" for p in takes})
    return BuildResult(3 if left_out else 0, out, used, left_out, manifest)


def _session_summary(s: Session) -> dict:
    info = s.info
    return {"name": s.name, "subject": info.get("subject"), "operator": info.get("operator"),
            "sensor": info.get("sensor"), "created": info.get("created"),
            "consent_recorded": (info.get("consent") or {}).get("recorded")}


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


def _check_out(out: Path) -> None:
    if not out.exists():
        return
    if not out.is_dir():
        raise ReachError(f"{out}: exists and is not a folder; not overwriting it")
    if any(out.iterdir()) and not is_previous_build(out):
        raise ReachError(f"{out}: folder exists and is not a dataset this command built; "
                         "not overwriting it (choose another --out)")


def is_previous_build(path: Path) -> bool:
    try:
        manifest = json.loads((Path(path) / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(manifest, dict) and manifest.get("kind") == MANIFEST_KIND


def _write(out: Path, table, manifest: dict, takes) -> None:
    import pyarrow.parquet as pq

    from .card import dataset_card

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.building-", dir=out.parent))
    try:
        parquet = tmp / "takes.parquet"
        # Fixed writer settings and no timestamps in the data: the same inputs give the same
        # bytes. pyarrow stamps only its own version ("created_by") into the file.
        pq.write_table(table, parquet, compression="zstd", compression_level=1,
                       use_dictionary=["take_id", "session", "split", "label_source", "hands"],
                       write_statistics=False, row_group_size=max(1, table.num_rows))
        atomic_write_text(tmp / "README.md", dataset_card(manifest, takes))
        manifest["outputs"] = {"takes.parquet": sha256_file(parquet),
                               "README.md": sha256_file(tmp / "README.md")}
        atomic_write_json(tmp / "manifest.json", manifest)
        # The temporary files are private (mkstemp); a dataset is for sharing.
        for f in tmp.iterdir():
            os.chmod(f, 0o644)
        os.chmod(tmp, 0o755)
        _replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _replace_dir(new: Path, out: Path) -> None:
    """Put folder `new` at `out`. A previous build there is moved aside first and deleted
    after: between the two renames `out` is briefly absent, never half-written."""
    if not out.exists():
        os.rename(new, out)
        return
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    os.rename(out, old)
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


# --- benchmark -----------------------------------------------------------------------------
def make_sim_session(root, n_takes: int, seed: int = 0) -> Session:
    """A session of `n_takes` simulated takes written through TakeWriter, labelled by
    `reach label auto`'s library path (the benchmark's input)."""
    from ..capture.frames import TakePlan
    from ..capture.sim import SimSource
    from ..capture.takefile import TakeWriter
    from .autolabel import label_session

    session = Session.create_or_open(root, subject="bench", operator="bench", sensor_kind="sim")
    sim = SimSource(seed)
    for i in range(1, n_takes + 1):
        take = sim.simulate(TakePlan(i))
        tid, path = session.new_take_path()
        writer = TakeWriter(path, {"take_id": tid, "source": "sim", **sim.take_metadata()})
        for frame in take.frames:
            writer.write(frame, 0)
        writer.close()
    label_session(session, LabelStore(session.root))
    return session


_BENCH_CHILD = """
import json, resource, sys, time
from reach.dataset.build import BuildOptions, build_dataset
t0 = time.perf_counter()
result = build_dataset([sys.argv[1]], sys.argv[2], BuildOptions())
seconds = time.perf_counter() - t0
peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": seconds, "peak_kb": peak_kb, "used": len(result.used),
                  "exit_code": result.exit_code}))
"""


def bench_build(tmpdir, n_takes: int = 600, seed: int = 0) -> dict:
    """Time `build_dataset` on `n_takes` simulated, auto-labelled takes of about 100 frames.

    The takes are made and labelled first (not timed). The build runs in a fresh Python
    process; its time excludes that process's start and imports, and its peak memory is the
    process's peak resident set (resource.getrusage ru_maxrss), interpreter and imports
    included. Prints and returns {"build_600_s", "build_600_peak_mb", ...}.
    """
    import subprocess
    import sys

    tmpdir = Path(tmpdir)
    session = make_sim_session(tmpdir / "bench_session", n_takes, seed)
    frames = sum(read_take(p).n_frames for p in session.take_paths())
    proc = subprocess.run([sys.executable, "-c", _BENCH_CHILD, str(session.root),
                           str(tmpdir / "bench_dataset")], capture_output=True, text=True, check=True)
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    out = {
        "build_600_s": round(child["seconds"], 3),
        "build_600_peak_mb": round(child["peak_kb"] / 1024, 1),
        "takes": n_takes, "takes_used": child["used"], "source_frames": frames,
        "peak_memory_method": "resource.getrusage(RUSAGE_SELF).ru_maxrss of the build process",
    }
    print(json.dumps(out))
    return out
