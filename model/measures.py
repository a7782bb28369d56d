"""Quality measures for generated (and real) reach-and-place motions. NumPy (hand_points also
takes a torch tensor, so that the soft goal loss measures the same hand points).

The paper reports no numbers; these are the field's usual measures, defined in
docs/reference/model.md ("Measuring quality"). Every function takes motions as positions in
metres, shaped (N, T, 25, 3) (or (T, 25, 3) for one clip where noted), Y up, and returns plain
floats or new arrays. Nothing here knows about models or files.

Sources for the definitions:
- goal success at 10 cm: the wrist-goal threshold of WANDR (Diomataris et al., CVPR 2024);
- foot skating: GMD (Karunratanakul et al., ICCV 2023) / OmniControl (Xie et al., ICLR 2024):
  contact below 5 cm in two consecutive frames, skating above 0.5 m/s both per frame and after
  a size-5 moving average;
- Frechet distance: Heusel et al. 2017 (FID), here on a small fixed feature space;
- precision / recall: Kynkaanniemi et al., "Improved Precision and Recall Metric for Assessing
  Generative Models", NeurIPS 2019 (k-nearest-neighbour balls, k = 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach.core.geometry import is_torch
from reach.core.skeleton import FEET, HANDS, PARENTS, hand_point

SUCCESS_M = 0.10          # goal success threshold (WANDR's wrist-goal threshold)
CONTACT_HEIGHT_M = 0.05   # a foot closer to the floor than this is in contact
SKATE_SPEED_M_S = 0.5     # a foot in contact moving faster than this skates
SKATE_WINDOW = 5          # moving-average size for the skating speed
FLOOR_PERCENTILE = 5.0    # floor estimate: this low percentile of foot heights
STD_FLOOR_M = 0.01        # feature whitening: smallest standard deviation used, metres

_BONE_CHILDREN = np.array([j for j, p in enumerate(PARENTS) if p >= 0])
_BONE_PARENTS = np.array([p for p in PARENTS if p >= 0])


def _batch(motions) -> np.ndarray:
    m = np.asarray(motions, dtype=np.float64)
    if m.ndim == 3:
        m = m[None]
    if m.ndim != 4 or m.shape[-2:] != (25, 3):
        raise ValueError(f"motions must be (N, T, 25, 3), got {m.shape}")
    return m


# --- goals ---------------------------------------------------------------------------------
# Goal error and success have this one definition: `reach evaluate`, the training metric in
# metrics.jsonl (model.goals.training_goal_metrics) and the hard counterpart of the fast
# preset's soft goal loss (model.goals.hard_goal_loss) all call goal_errors.
def hand_points(motions):
    """(N, T, 3, 3): the effector points of skeleton.HANDS (HandLeft, HandRight, their
    midpoint for a two-handed carry) in that order, each from skeleton.hand_point.

    NumPy input is checked and batched; a torch tensor (..., T, 25, 3) keeps its type and
    graph, so the soft goal loss measures the same points.
    """
    if is_torch(motions):
        import torch
        return torch.stack([hand_point(motions, h) for h in HANDS], dim=-2)
    m = _batch(motions)
    return np.stack([hand_point(m, h) for h in HANDS], axis=2)


@dataclass(frozen=True)
class GoalErrors:
    pick: np.ndarray        # (N,) metres: closest any hand point comes to the pick goal
    place: np.ndarray       # (N,) metres: closest it comes to the place goal after the pick
    pick_frame: np.ndarray  # (N,) the frame of the closest approach to the pick goal
    place_frame: np.ndarray | None = None  # (N,) the same for the place goal, after the pick


def place_frames_allowed(pick_frame, frames: int) -> np.ndarray:
    """(N, T) bool: the frames whose place distance counts, those strictly after the pick
    frame (a motion must pick before it places); a pick on the last frame allows only it.

    Strictly after, not "from the pick frame on": that is the evaluation's rule, which the
    training metric's copy (>=) now follows too.
    """
    pick_frame = np.asarray(pick_frame)
    return np.arange(frames)[None, :] > np.minimum(pick_frame, frames - 2)[:, None]


def goal_errors(motions, pick, place) -> GoalErrors:
    """Pick and place errors of each motion against its goals ((3,) or (N, 3) each).

    The pick error is the smallest distance from HandLeft, HandRight or their midpoint to the
    pick goal over all frames; the place error the same for the place goal over the frames
    after that pick frame (place_frames_allowed). When the pick is closest on the last frame
    there is no later frame, and the last frame is used.
    """
    pts = hand_points(motions)
    n, t = pts.shape[:2]
    pick = np.broadcast_to(np.asarray(pick, np.float64), (n, 3))
    place = np.broadcast_to(np.asarray(place, np.float64), (n, 3))
    d_pick = np.linalg.norm(pts - pick[:, None, None, :], axis=-1).min(axis=2)    # (N, T)
    d_place = np.linalg.norm(pts - place[:, None, None, :], axis=-1).min(axis=2)  # (N, T)
    pick_frame = d_pick.argmin(axis=1)
    d_after = np.where(place_frames_allowed(pick_frame, t), d_place, np.inf)
    return GoalErrors(d_pick.min(axis=1), d_after.min(axis=1), pick_frame, d_after.argmin(axis=1))


def effector_goal_errors(motions, pick, place) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) pick and (N, 3) place errors of each effector of skeleton.HANDS on its own.

    Effector e's pick error is its smallest distance to the pick goal over all frames; its
    place error its smallest distance to the place goal strictly after that frame
    (place_frames_allowed): the one effector carries the object from pick to place.
    """
    pts = hand_points(motions)
    n, t = pts.shape[:2]
    pick = np.broadcast_to(np.asarray(pick, np.float64), (n, 3))
    place = np.broadcast_to(np.asarray(place, np.float64), (n, 3))
    d_pick = np.linalg.norm(pts - pick[:, None, None, :], axis=-1)    # (N, T, 3)
    d_place = np.linalg.norm(pts - place[:, None, None, :], axis=-1)  # (N, T, 3)
    frame = d_pick.argmin(axis=1)                                     # (N, 3)
    allowed = np.stack([place_frames_allowed(frame[:, e], t) for e in range(pts.shape[2])], axis=-1)
    return d_pick.min(axis=1), np.where(allowed, d_place, np.inf).min(axis=1)


def strict_goal_score(motions, pick, place) -> np.ndarray:
    """(N,) metres: for the effector (left hand, right hand or their midpoint) that does best,
    the larger of its pick error and its place error after that pick. A motion succeeds at both
    goals by the strict rule (strict_success) exactly when this is within the threshold;
    goal-checked sampling (generate.select_by_goals) keeps the draw where it is smallest."""
    e_pick, e_place = effector_goal_errors(motions, pick, place)
    return np.maximum(e_pick, e_place).min(axis=1)


def strict_success(motions, pick, place, threshold_m: float = SUCCESS_M) -> dict:
    """success_10cm_strict: fractions of samples in which one and the same effector (left
    hand, right hand or the hands' midpoint) comes within the threshold of the pick goal
    ("pick"), of the place goal after its own closest pick ("place"), and of both ("both"):
    what carrying an object means. A pick with the left hand and a place with the right
    passes the lenient success_10cm but not this."""
    e_pick, e_place = effector_goal_errors(motions, pick, place)
    ok_pick, ok_place = e_pick <= threshold_m, e_place <= threshold_m
    return {"pick": float(ok_pick.any(axis=1).mean()), "place": float(ok_place.any(axis=1).mean()),
            "both": float((ok_pick & ok_place).any(axis=1).mean())}


def goal_summary(errors: GoalErrors, threshold_m: float = SUCCESS_M) -> dict:
    """Median errors in cm and success rates (fractions) at pick, place and both in one sample."""
    ok_pick, ok_place = errors.pick <= threshold_m, errors.place <= threshold_m
    return {
        "goal_error_cm": {"pick": float(np.median(errors.pick) * 100),
                          "place": float(np.median(errors.place) * 100)},
        "success_10cm": {"pick": float(ok_pick.mean()), "place": float(ok_place.mean()),
                         "both": float((ok_pick & ok_place).mean())},
    }


# --- skeleton ------------------------------------------------------------------------------
def bone_length_error(motions, reference_lengths) -> float:
    """Mean |L - L_ref| / L_ref over the 24 bones, all frames and all motions."""
    m = _batch(motions)
    ref = np.asarray(reference_lengths, np.float64).reshape(25)[_BONE_CHILDREN]
    lengths = np.linalg.norm(m[:, :, _BONE_CHILDREN] - m[:, :, _BONE_PARENTS], axis=-1)
    return float(np.mean(np.abs(lengths - ref) / ref))


def root_drift(motions) -> float:
    """Mean horizontal (x, z) path length of the root over a clip, metres.

    The paper's absolute-root ablation shows "the entire skeleton drifts": a root that slides
    about while the body acts travels further than a real actor's root, who mostly stands and
    takes a step or two.
    """
    root = _batch(motions)[:, :, 0][..., [0, 2]]
    return float(np.linalg.norm(np.diff(root, axis=1), axis=-1).sum(axis=1).mean())


# --- feet ----------------------------------------------------------------------------------
def estimate_floor(motions, percentile: float = FLOOR_PERCENTILE) -> float:
    """Floor height (y) as a low percentile of both feet's heights over all frames.

    Kinect's origin is the sensor, and the Foot joints sit a little above the floor plane
    even when planted: the feet's own low percentile is the height at which they rest.
    """
    m = _batch(motions)
    return float(np.percentile(m[:, :, list(FEET), 1], percentile))


def _moving_average(x: np.ndarray, size: int) -> np.ndarray:
    """Centred moving average along the last axis, zero beyond the ends (GMD's convention)."""
    pad = [(0, 0)] * (x.ndim - 1) + [(size // 2, size - 1 - size // 2)]
    c = np.cumsum(np.pad(x, pad), axis=-1)
    c = np.concatenate([np.zeros_like(c[..., :1]), c], axis=-1)
    return (c[..., size:] - c[..., :-size]) / size


def skating_frames(motions, floor_y: float, fps, contact_m: float = CONTACT_HEIGHT_M,
                   speed_m_s: float = SKATE_SPEED_M_S, window: int = SKATE_WINDOW) -> np.ndarray:
    """(N, T-1) bool: either foot skates between frames t and t+1.

    A foot is in contact when it is under `contact_m` above the floor at both frames; it skates
    when its horizontal speed exceeds `speed_m_s` both on that step and after a `window`-frame
    moving average of the speed.
    """
    m = _batch(motions)
    fps = np.broadcast_to(np.asarray(fps, np.float64), (m.shape[0],))
    feet = m[:, :, list(FEET)]                                        # (N, T, 2, 3)
    height = feet[..., 1] - floor_y
    contact = (height[:, :-1] < contact_m) & (height[:, 1:] < contact_m)  # (N, T-1, 2)
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=1), axis=-1) * fps[:, None, None]
    smooth = np.moveaxis(_moving_average(np.moveaxis(speed, 1, -1), window), -1, 1)
    return (contact & (speed > speed_m_s) & (smooth > speed_m_s)).any(axis=-1)


def foot_skating_ratio(motions, floor_y: float, fps, **kwargs) -> float:
    """Skating frames / (T - 1), averaged over motions."""
    return float(skating_frames(motions, floor_y, fps, **kwargs).mean())


# --- smoothness ----------------------------------------------------------------------------
def jitter_per_clip(motions, fps) -> np.ndarray:
    """(N,) mean over joints and frames of |third difference of position| * fps^3, m/s^3.

    `fps` is the clips' frame rate (scalar or (N,)). The evaluation passes one rate for every
    set (its stated rule, see reach.model.evaluation.evaluate.MEASURE_RATE_RULE): a 32-frame clip
    resampled from a 3.3 s action plays at about 10 Hz, not the sensor's 30.
    """
    m = _batch(motions)
    fps = np.broadcast_to(np.asarray(fps, np.float64), (m.shape[0],))
    third = np.diff(m, n=3, axis=1)
    return np.linalg.norm(third, axis=-1).mean(axis=(1, 2)) * fps ** 3


def jitter(motions, fps) -> float:
    return float(jitter_per_clip(motions, fps).mean())


def high_frequency_energy(motions, fraction: float = 0.5) -> float:
    """Share of joint-velocity spectral energy above `fraction` of the Nyquist frequency.

    A low-passed ("underwater") motion puts less of its energy in the upper band. Velocities
    (first differences) are used so that the large, slow displacement of a reach does not
    swamp the spectrum; each channel's mean velocity is removed and a Hann window applied
    first, so that a clip's two ends, which differ, do not leak into the upper band as if
    they were a jump. Frame-rate free: the band is relative to each clip's own Nyquist
    frequency.
    """
    m = _batch(motions)
    vel = np.diff(m, axis=1)
    vel = (vel - vel.mean(axis=1, keepdims=True)) * np.hanning(vel.shape[1])[None, :, None, None]
    power = np.abs(np.fft.rfft(vel, axis=1)) ** 2                  # (N, F, 25, 3)
    freqs = np.fft.rfftfreq(vel.shape[1])                          # cycles per frame, 0..0.5
    high = freqs > fraction * 0.5
    total = power.sum()
    return float(power[:, high].sum() / total) if total > 0 else 0.0


# --- diversity -----------------------------------------------------------------------------
def apd(samples) -> float:
    """Average pairwise distance of K samples: 1/(K(K-1)) sum_{i != j} ||Y_i - Y_j||, metres.

    ||.|| is the L2 norm over all joints, frames and coordinates of a sample.
    """
    y = _batch(samples).reshape(len(samples), -1)
    k = len(y)
    if k < 2:
        raise ValueError("APD needs at least two samples")
    # Differences taken directly (not through a Gram matrix) so that copies give exactly 0.
    total = sum(np.linalg.norm(y[i + 1:] - y[i], axis=1).sum() for i in range(k - 1))
    return float(2 * total / (k * (k - 1)))


def nearest_goal_groups(query_goals, pool_goals, k: int) -> np.ndarray:
    """(M, k) indices of the k pool entries whose 6-d goals (pick, place) lie nearest each query.

    Real takes never repeat a goal pair exactly, so the real counterpart of "K samples at fixed
    goals" is the K takes with the nearest goals.
    """
    q = np.asarray(query_goals, np.float64)
    p = np.asarray(pool_goals, np.float64)
    d = np.linalg.norm(q[:, None, :] - p[None, :, :], axis=-1)
    return np.argsort(d, axis=1, kind="stable")[:, :k]


# --- distributions -------------------------------------------------------------------------
@dataclass(frozen=True)
class FeatureSpace:
    """Fixed features for distribution measures: PCA of whitened positions.

    Each motion's positions (T x 25 x 3, body frame) are flattened, whitened per dimension
    with the training split's mean and standard deviation, and projected on the training
    split's first `n` principal axes (at most 16: with about 60 held-out clips the covariance
    of more features is singular and the Frechet distance mostly estimation bias).
    """

    mean: np.ndarray        # (D,)
    std: np.ndarray         # (D,)
    components: np.ndarray  # (n, D) orthonormal rows

    @classmethod
    def fit(cls, train_motions, n_components: int = 16) -> FeatureSpace:
        if not 1 <= n_components <= 16:
            raise ValueError("the feature space has 1 to 16 features")
        x = _batch(train_motions).reshape(len(train_motions), -1)
        mean = x.mean(0)
        # Floored at 1 cm: a dimension the data fixes by construction (the root at frame 0
        # sits at the origin) must not turn a generator's millimetre into a huge feature.
        std = np.maximum(x.std(0), STD_FLOOR_M)
        z = (x - mean) / std
        _, _, vt = np.linalg.svd(z, full_matrices=False)
        # A fixed sign per axis, so the same data always gives the same features.
        vt = vt[:n_components]
        signs = np.sign(vt[np.arange(len(vt)), np.abs(vt).argmax(1)])
        return cls(mean, std, vt * signs[:, None])

    def transform(self, motions) -> np.ndarray:
        x = _batch(motions).reshape(len(motions), -1)
        return ((x - self.mean) / self.std) @ self.components.T


def _sqrt_psd(s: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(s)
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def frechet_distance(a, b, eps: float = 1e-6) -> float:
    """||mu_a - mu_b||^2 + Tr(S_a + S_b - 2 sqrt(S_a S_b)) of two feature sets (n, d).

    Tr sqrt(S_a S_b) is computed as the trace of sqrt(sqrt(S_a) S_b sqrt(S_a)), which has the
    same eigenvalues and is symmetric, so no complex square root is needed; eps * I is added
    to both covariances when either is singular.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    mu = a.mean(0) - b.mean(0)
    sa, sb = np.atleast_2d(np.cov(a, rowvar=False)), np.atleast_2d(np.cov(b, rowvar=False))
    d = len(sa)
    tiny = 1e-10 * max(np.trace(sa), np.trace(sb), 1e-12) / d
    if np.linalg.eigvalsh(sa).min() < tiny or np.linalg.eigvalsh(sb).min() < tiny:
        sa, sb = sa + eps * np.eye(d), sb + eps * np.eye(d)
    ra = _sqrt_psd(sa)
    cross = np.sqrt(np.clip(np.linalg.eigvalsh(ra @ sb @ ra), 0, None)).sum()
    return max(float(mu @ mu + np.trace(sa) + np.trace(sb) - 2 * cross), 0.0)


def mean_frechet(groups, b) -> float:
    """The mean Frechet distance of each set in `groups` (G, n, d), or of one set (n, d), to b:
    G draws at the same goals, each the size of b, measured as one draw is and averaged."""
    groups = np.asarray(groups, np.float64)
    if groups.ndim == 2:
        groups = groups[None]
    return float(np.mean([frechet_distance(g, b) for g in groups]))


def bootstrap_frechet(a, b, n_boot: int = 200, seed: int = 0, level: float = 0.95,
                      paired: bool = True):
    """(low, high) bootstrap interval of the Frechet distance of feature sets a and b.

    `a` may also be G draws (G, n, d) at b's rows' goals: the statistic is then mean_frechet.
    Paired (the default, for equal sizes): one resample of row indices serves both sets (and
    every draw), which keeps each generated motion with the held-out take whose goals it was
    sampled at. Drawing with replacement repeats motions, and repeats alone inflate the
    distance (its covariance estimates get noisier), so the percentile interval is shifted
    back by the resamples' mean excess over the estimate: the interval is centred on the
    estimate with the bootstrap's spread. Clipped at 0.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    groups = a if a.ndim == 3 else a[None]
    if paired and groups.shape[1] != len(b):
        raise ValueError("a paired bootstrap needs equal sizes")
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(n_boot):
        ia = rng.integers(0, groups.shape[1], groups.shape[1])
        ib = ia if paired else rng.integers(0, len(b), len(b))
        values.append(mean_frechet(groups[:, ia], b[ib]))
    estimate = mean_frechet(groups, b)
    bias = float(np.mean(values)) - estimate
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail]) - bias
    return max(float(low), 0.0), max(float(high), 0.0)


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2 * a @ b.T
    return np.sqrt(np.maximum(sq, 0.0))


def knn_radii(features, k: int = 3) -> np.ndarray:
    """Distance from each point to its k-th nearest other point of the same set."""
    f = np.asarray(features, np.float64)
    if len(f) <= k:
        raise ValueError(f"k-NN manifold needs more than k={k} points, got {len(f)}")
    d = _pairwise(f, f)
    np.fill_diagonal(d, np.inf)
    return np.sort(d, axis=1)[:, k - 1]


def _coverage(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> float:
    """Fraction of `points` inside at least one ball (centre, radius)."""
    return float((_pairwise(points, centres) <= radii[None, :]).any(axis=1).mean())


def precision_recall(generated, real, k: int = 3) -> tuple[float, float]:
    """Kynkaanniemi et al. 2019: precision = share of generated samples inside the real
    k-NN manifold; recall = share of real samples inside the generated one."""
    g, r = np.asarray(generated, np.float64), np.asarray(real, np.float64)
    return _coverage(g, r, knn_radii(r, k)), _coverage(r, g, knn_radii(g, k))


__all__ = [
    "SUCCESS_M", "GoalErrors", "goal_errors", "goal_summary", "effector_goal_errors", "strict_success",
    "hand_points", "place_frames_allowed", "bone_length_error",
    "root_drift", "estimate_floor", "skating_frames", "foot_skating_ratio", "jitter",
    "jitter_per_clip", "high_frequency_energy", "apd", "nearest_goal_groups", "FeatureSpace",
    "frechet_distance", "mean_frechet", "bootstrap_frechet", "knn_radii", "precision_recall",
]
