"""Datasets for the model tests.

`model_dataset` (a pytest fixture) builds one from the project's simulated fixture session
with the real `reach label` and `reach build-dataset` commands. `write_dataset(folder, n)`
writes one in the contract's format directly from smooth synthetic reach-and-place motions,
in seconds and at any size: the data-format tests and the larger tuning sets use it.

The actor: a standing Kinect skeleton (body frame, Y up, facing -Z) whose hand (or both
hands) follows minimum-jerk segments (Flash and Hogan 1985) from rest to the pick goal, to the
place goal, and back toward rest; the spine bends and turns toward the hand's target, the
pelvis drops and moves back when reaching low, arms and legs are solved by two-bone IK with the
feet planted. Timing, lean and elbow swing vary per take, so fixed goals still give varied
motion. Goals are the (retargeted) hand positions at the labelled frames, as the contract says.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reach.core.geometry import unit
from reach.core.skeleton import JOINT, JOINT_NAMES, N_JOINTS, PARENTS, bone_lengths
from reach.dataset.representation import a_to_r, reference_rotations, retarget

REST = {
    "SpineBase": (0, 0, 0), "SpineMid": (0, 0.30, 0.01), "SpineShoulder": (0, 0.52, 0.0),
    "Neck": (0, 0.60, 0.0), "Head": (0, 0.76, -0.02),
    "ShoulderLeft": (0.18, 0.48, 0.0), "ElbowLeft": (0.22, 0.22, 0.02), "WristLeft": (0.24, -0.02, 0.0),
    "HandLeft": (0.245, -0.09, -0.01), "HandTipLeft": (0.25, -0.16, -0.01), "ThumbLeft": (0.23, -0.07, -0.05),
    "HipLeft": (0.08, -0.05, 0.0), "KneeLeft": (0.09, -0.48, -0.02), "AnkleLeft": (0.09, -0.88, 0.02),
    "FootLeft": (0.09, -0.92, -0.10),
}
for _name, _p in list(REST.items()):
    if "Left" in _name:
        REST[_name.replace("Left", "Right")] = (-_p[0], _p[1], _p[2])
REST_POSE = np.array([REST[n] for n in JOINT_NAMES], float)
FLOOR_Y = -0.95


def _min_jerk(tau):
    tau = np.clip(tau, 0.0, 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([np.ones_like(a), 0 * a, 0 * a], -1),
                     np.stack([0 * a, c, -s], -1), np.stack([0 * a, s, c], -1)], -2)


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, 0 * a, s], -1), np.stack([0 * a, np.ones_like(a), 0 * a], -1),
                     np.stack([-s, 0 * a, c], -1)], -2)


def _two_bone(root, target, l1, l2, pole):
    """Middle joint of a two-bone chain from root toward target, bending toward pole."""
    d = target - root
    dist = np.clip(np.linalg.norm(d, axis=-1, keepdims=True), 1e-6, l1 + l2 - 1e-4)
    axis = d / np.linalg.norm(d, axis=-1, keepdims=True)
    end = root + axis * dist
    a = (l1**2 - l2**2 + dist**2) / (2 * dist)
    h = np.sqrt(np.clip(l1**2 - a**2, 0, None))
    bend = pole - (pole * axis).sum(-1, keepdims=True) * axis
    bend = bend / np.clip(np.linalg.norm(bend, axis=-1, keepdims=True), 1e-9, None)
    return root + axis * a + bend * h, end


def simulate_take(rng: np.random.Generator, frames: int, pick, place, hands: str):
    """Positions (frames, 25, 3) of one take, and the labelled pick and place frames."""
    t = np.linspace(0, 1, frames)
    t_pick = rng.uniform(0.3, 0.45)
    t_place = rng.uniform(0.68, 0.82)
    lift = rng.uniform(0.03, 0.08)
    rest_hand = REST_POSE[JOINT["HandRight" if hands != "left" else "HandLeft"]]
    # The hand target along rest -> pick -> place -> partly back, with a lift in between.
    s1 = _min_jerk(t / t_pick)[:, None]
    s2 = _min_jerk((t - t_pick - 0.04) / (t_place - t_pick - 0.04))[:, None]
    s3 = _min_jerk((t - t_place - 0.04) / (0.96 - t_place))[:, None]
    target = rest_hand + (pick - rest_hand) * s1
    target = target + (place - pick) * s2 + np.array([0, lift, 0]) * np.sin(np.pi * s2)
    target = target + (0.4 * (rest_hand - place)) * s3
    # Spine: bend toward low and far targets, turn toward sideways ones, per-take style.
    low = np.clip(-0.12 - target[:, 1], 0, None)
    lean_gain = rng.uniform(0.8, 1.4)
    lean = np.clip(lean_gain * (low * 2.2 + np.clip(-target[:, 2] - 0.35, 0, None) * 0.8), 0, 1.4)
    turn = np.arctan2(-target[:, 0], 0.6) * rng.uniform(0.3, 0.6)
    drop = rng.uniform(0.15, 0.35) * np.clip(low, 0, 1.0)
    back = rng.uniform(0.05, 0.15) * np.clip(low, 0, 1.0)
    root = np.stack([0 * t, -drop, back], -1)
    root = root - root[:1]
    pose = np.repeat(REST_POSE[None], frames, 0)
    spine = _rot_y(turn) @ _rot_x(-lean)  # lean forward = toward -Z
    upper = [JOINT[n] for n in ("SpineMid", "SpineShoulder", "Neck", "Head", "ShoulderLeft", "ShoulderRight")]
    out = np.empty_like(pose)
    out[:] = root[:, None] + pose
    out[:, upper] = root[:, None] + np.einsum("tab,tjb->tja", spine, pose[:, upper])
    head_lead = rng.uniform(0.0, 0.25)
    head = JOINT["Head"]
    out[:, head] += head_lead * (target - out[:, head]) * 0.15
    # Legs: feet planted, hips move with the pelvis.
    for side in ("Left", "Right"):
        hip, knee, ankle, foot = (JOINT[n + side] for n in ("Hip", "Knee", "Ankle", "Foot"))
        l1 = np.linalg.norm(REST_POSE[knee] - REST_POSE[hip])
        l2 = np.linalg.norm(REST_POSE[ankle] - REST_POSE[knee])
        anchor = np.repeat(REST_POSE[ankle][None], frames, 0)
        out[:, knee], out[:, ankle] = _two_bone(out[:, hip], anchor, l1, l2, np.array([0, 0, -1.0]))
        out[:, foot] = REST_POSE[foot]
    # Arms: the active hand(s) track the target; the other arm hangs with the torso.
    active = {"left": ["Left"], "right": ["Right"], "both": ["Left", "Right"]}[hands]
    swing = rng.uniform(-0.3, 0.3)
    for side in ("Left", "Right"):
        sh, el, wr, ha, tip, th = (JOINT[n + side] for n in ("Shoulder", "Elbow", "Wrist", "Hand", "HandTip", "Thumb"))
        sign = 1 if side == "Left" else -1
        if side in active:
            goal = target + (np.array([sign * 0.12, 0, 0]) if hands == "both" else 0)
        else:
            goal = out[:, sh] + (REST_POSE[ha] - REST_POSE[sh])
        l_hand = np.linalg.norm(REST_POSE[ha] - REST_POSE[wr])
        direction = unit(goal - out[:, sh])
        wrist_goal = goal - direction * l_hand
        l1 = np.linalg.norm(REST_POSE[el] - REST_POSE[sh])
        l2 = np.linalg.norm(REST_POSE[wr] - REST_POSE[el])
        pole = np.array([sign * 0.8, -0.6 + swing, 0.3])
        out[:, el], out[:, wr] = _two_bone(out[:, sh], wrist_goal, l1, l2, pole)
        fore = unit(out[:, wr] - out[:, el])
        out[:, ha] = out[:, wr] + fore * l_hand
        out[:, tip] = out[:, ha] + fore * np.linalg.norm(REST_POSE[tip] - REST_POSE[ha])
        side_dir = unit(np.cross(fore, np.array([0, 1.0, 0])) * -sign + np.array([0, 0, -0.5]))
        out[:, th] = out[:, wr] + unit(fore + side_dir) * np.linalg.norm(REST_POSE[th] - REST_POSE[wr])
    pick_frame = int(round(t_pick * (frames - 1)))
    place_frame = int(round(t_place * (frames - 1)))
    return out - out[:1, :1], pick_frame, place_frame


def _hand_point(p, hands):
    if hands == "both":
        return (p[JOINT["HandLeft"]] + p[JOINT["HandRight"]]) / 2
    return p[JOINT["HandLeft" if hands == "left" else "HandRight"]]


def draw_hands(rng: np.random.Generator, pick) -> str:
    """One take's hands by make_takes's rule: left 35 %, right 45 %, both 20 %, a hand far from
    its side's goals swapped for the other one."""
    hands = str(rng.choice(["left", "right", "both"], p=[0.35, 0.45, 0.2]))
    if hands == "left" and pick[0] < -0.2:
        return "right"
    if hands == "right" and pick[0] > 0.2:
        return "left"
    return hands


def make_takes(n: int, frames: int = 32, seed: int = 0, noise_m: float = 0.004):
    """n synthetic takes: raw positions (n, frames, 25, 3), planned goals (n, 6), hands, frames."""
    rng = np.random.default_rng(seed)
    picks = np.stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.75, 0.5, n), rng.uniform(-0.65, -0.25, n)], 1)
    places = np.stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.5, 0.8, n), rng.uniform(-0.65, -0.25, n)], 1)
    hands = rng.choice(["left", "right", "both"], size=n, p=[0.35, 0.45, 0.2])
    hands = np.where((hands == "left") & (picks[:, 0] < -0.2), "right", hands)
    hands = np.where((hands == "right") & (picks[:, 0] > 0.2), "left", hands)
    raw, pick_frames, place_frames = [], [], []
    for i in range(n):
        p, fp, fq = simulate_take(rng, frames, picks[i], places[i], str(hands[i]))
        raw.append(p + rng.normal(0, noise_m, p.shape))
        pick_frames.append(fp)
        place_frames.append(fq)
    raw = np.stack(raw)
    raw = raw - raw[:, :1, :1]
    return raw, np.concatenate([picks, places], 1), hands, np.array(pick_frames), np.array(place_frames)


def write_dataset(folder, n_takes: int = 24, frames: int = 32, seed: int = 0, val_fraction: float = 0.2,
                  duration_s: float = 3.3) -> Path:
    """A DATASET folder (takes.parquet, manifest.json) per the dataset contract."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    raw, planned, hands, pick_frames, place_frames = make_takes(n_takes, frames, seed)
    rng = np.random.default_rng(seed + 1)
    n_val = max(1, int(round(n_takes * val_fraction))) if n_takes > 2 else 0
    split = np.array(["train"] * n_takes, dtype=object)
    split[rng.permutation(n_takes)[:n_val]] = "val"
    train = split == "train"
    lengths = bone_lengths(raw[train]).reshape(-1, N_JOINTS).mean(0)
    ref_dirs = unit(raw[train, 0] - raw[train, 0][:, [max(p, 0) for p in PARENTS]]).mean(0)
    ref_dirs[0] = (0, 0, 1)
    ref_dirs = unit(ref_dirs)
    rots = reference_rotations(ref_dirs)
    positions = retarget(raw, lengths, rots)
    relative = a_to_r(positions, rots)
    goals = np.zeros((n_takes, 6))
    for i in range(n_takes):
        goals[i, :3] = _hand_point(positions[i, pick_frames[i]], hands[i])
        goals[i, 3:] = _hand_point(positions[i, place_frames[i]], hands[i])

    def stats(x):
        flat = x[train].reshape(-1, N_JOINTS * 3)
        return {"mean": flat.mean(0).tolist(), "std": np.maximum(flat.std(0), 1e-6).tolist()}

    durations = np.random.default_rng(seed + 2).uniform(0.8, 1.2, n_takes) * duration_s
    take_ids = [f"S1/{i + 1:04d}" for i in range(n_takes)]
    f32 = lambda a: pa.array([row.astype(np.float32).ravel().tolist() for row in a], pa.list_(pa.float32()))  # noqa: E731
    table = pa.table({
        "take_id": take_ids, "session": ["S1"] * n_takes, "split": split.tolist(),
        "mirrored": [False] * n_takes, "label_source": ["auto"] * n_takes,
        "pick": f32(goals[:, :3]), "place": f32(goals[:, 3:]),
        "pick_raw": f32(planned[:, :3]), "place_raw": f32(planned[:, 3:]),
        "pick_frame": pa.array(pick_frames, pa.int32()), "place_frame": pa.array(place_frames, pa.int32()),
        "hands": hands.tolist(), "floor_y": pa.array([FLOOR_Y] * n_takes, pa.float32()),
        "duration_s": pa.array(durations, pa.float32()), "source_frames": pa.array([100] * n_takes, pa.int32()),
        "inferred_fraction": pa.array([0.0] * n_takes, pa.float32()), "recovered": [False] * n_takes,
        "positions_raw": f32(raw), "positions": f32(positions), "relative": f32(relative),
    })
    pq.write_table(table, folder / "takes.parquet")
    manifest = {
        "schema_version": 1, "reach_version": "test", "frames": frames, "source_fps": 30,
        "joint_names": list(JOINT_NAMES), "parents": list(PARENTS),
        "bone_lengths": lengths.tolist(), "reference_directions": ref_dirs.tolist(),
        "reference_rotations": rots.tolist(),
        "frame": "root at the origin at frame 0, Y up, facing -Z", "units": "metres",
        "normalisation": {"relative": stats(relative), "positions": stats(positions)},
        "goal_min": goals[train].min(0).tolist(), "goal_max": goals[train].max(0).tolist(),
        "mean_duration_s": float(durations[train].mean()),
        "splits": {"train": int(train.sum()), "val": int((~train).sum())},
        "inputs": [], "left_out": [], "cleaning": {}, "outputs": {}, "seed": seed, "options": {"synthetic": True},
    }
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return folder


# --- shared pytest fixtures (import them into a test module to use them) -------------------
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def model_dataset(tmp_path_factory):
    """The project's simulated fixture session, labelled and built by the real commands.

    `reach build-dataset --mirror` on fixtures/sim/lab1: 6 usable takes (its crash-cut take
    0007 has no label, so the build exits 3), mirrored to 12, 32 frames, 10 train and 2 val.
    """
    import shutil

    from cli_helpers import FIXTURES, reach

    root = tmp_path_factory.mktemp("model_dataset")
    session = root / "lab1"
    shutil.copytree(FIXTURES / "sim" / "lab1", session)
    reach("label", "auto", session)
    out = root / "DATASET"
    proc = reach("build-dataset", session, "--out", out, "--mirror", "--val-fraction", "0.2", check=False)
    assert proc.returncode in (0, 3), proc.stderr
    return out


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, model_dataset):
    """A run trained for a few iterations (enough to exercise every file, not to learn)."""
    from reach.model.config import resolve
    from reach.model.train import train

    run = tmp_path_factory.mktemp("tiny_run") / "RUN"
    train(model_dataset, run, resolve(overrides=dict(iterations=4, batch_size=8, eval_every=2, checkpoint_every=2,
                                                     threads=1)))
    return run
