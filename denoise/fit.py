"""Fitting the trained generator to observed takes: the model part of `reach denoise`.

For a batch of takes at once, optimise per take the latent code, a small correction of its
goals, of its timing (a shift and a stretch of the action segment) and of its root origin, so
that the generated action, retargeted to the take's own bone lengths and interpolated onto the
take's own timestamps over its action segment, matches the observed joints in the body frame.

- Weights by tracking state (observe.py): tracked 1, inferred less, missing 0.
- Robust: Geman-McClure, rho(r) = r^2 / (r^2 + c^2) on each joint's distance, so a flipped or
  swapped limb (tens of cm off) costs at most its weight and cannot pull the fit. c is lowered
  from SCALE_START_M to SCALE_M over the first half of the steps (graduated non-convexity:
  far-off starts still see a gradient).
- Priors: the latent's own distribution (a Gaussian's squared norm over its variance, per
  dimension), and Gaussian priors on the goal, timing and origin corrections.
- Start: the best of CANDIDATES random codes per take under the same loss.
Truth never enters: the fit sees only the take file and its label.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from reach.core.progress import NULL_PROGRESS, Progress
from reach.core.skeleton import N_JOINTS
from reach.dataset.representation import ANCESTORS, bone_vectors
from reach.denoise.observe import Observation


@dataclass(frozen=True)
class FitParams:
    steps: int = 60
    candidates: int = 16
    lr: float = 0.05
    scale_m: float = 0.05          # Geman-McClure scale at the end
    scale_start_m: float = 0.20    # ... and at the start
    latent_prior: float = 0.02     # weight of the latent's mean squared (whitened) value
    goal_sigma_m: float = 0.05     # prior width of the goal correction
    origin_sigma_m: float = 0.05
    timing_sigma: float = 0.05     # of the shift (fraction of the segment) and the log stretch
    correction_prior: float = 0.002
    batch: int = 100
    seed: int = 0


@dataclass
class FitResult:
    positions: np.ndarray   # (S, 25, 3) the fitted motion on the segment's source frames, camera space
    residual_cm: float      # weighted mean distance to the observation over inlier samples
    goals: np.ndarray       # (6,) fitted goals, body frame
    goal_correction_cm: float
    timing_shift: float
    timing_stretch: float


def retarget_batch(positions, lengths):
    """positions (B, T, 25, 3) and lengths (B, 25) -> the same bone directions and root path
    with each take's own bone lengths: rToA(aToR(p), s) of representation.py, batched over
    shapes (the rotations cancel: R^T R = I)."""
    import torch
    bones = bone_vectors(positions)
    norm = bones.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    scaled = bones / norm * lengths[:, None, :, None]
    anc = torch.as_tensor(ANCESTORS, dtype=positions.dtype)
    return positions[:, :, :1] + torch.einsum("jk,btkc->btjc", anc, scaled)


def fit(model, observations: list[Observation], params: FitParams = FitParams(),
        targets: list[np.ndarray] | None = None, progress: Progress = NULL_PROGRESS) -> list[FitResult]:
    """Fit every observation (batched by params.batch). `targets` replaces the observed
    joints (camera space, full weight) to measure how closely the model can fit a given
    motion (the noise-free truth: the floor). `progress` advances by each batch's takes as
    they finish (its stretch is the caller's to start)."""
    out = []
    for s in range(0, len(observations), params.batch):
        part = observations[s:s + params.batch]
        tg = None if targets is None else targets[s:s + params.batch]
        out.extend(_fit_batch(model, part, params, tg))
        progress.advance(len(part))
    return out


def _fit_batch(model, obs: list[Observation], p: FitParams, targets):
    import torch

    torch.manual_seed(p.seed)
    b = len(obs)
    frames = model.frames
    seg_len = [o.segment.source_frames for o in obs]
    s_max = max(seg_len)
    y = np.zeros((b, s_max, N_JOINTS, 3))
    w = np.zeros((b, s_max, N_JOINTS))
    u = np.zeros((b, s_max))
    for i, o in enumerate(obs):
        rows = o.segment.rows
        n = seg_len[i]
        if targets is None:
            y[i, :n] = o.frame.to_body(np.nan_to_num(o.raw[rows]))
            w[i, :n] = o.weights[rows]
        else:
            y[i, :n] = o.frame.to_body(targets[i][rows])
            w[i, :n] = 1.0
        t = o.times[rows]
        u[i, :n] = (t - t[0]) / max(t[-1] - t[0], 1e-9)
    y_t = torch.as_tensor(y, dtype=torch.float32)
    w_t = torch.as_tensor(w, dtype=torch.float32)
    u_t = torch.as_tensor(u, dtype=torch.float32)
    goals0 = torch.as_tensor(np.stack([np.concatenate([o.pick, o.place]) for o in obs]), dtype=torch.float32)
    lengths = torch.as_tensor(np.stack([o.lengths for o in obs]), dtype=torch.float32)
    gen = model.generator
    for prm in gen.parameters():
        prm.requires_grad_(False)
    space = gen.space
    uniform = model.latent_distribution == "uniform"
    std = model.latent_std

    def latent(param):
        return torch.tanh(param) if uniform else param * std

    def predict(zp, dg, shift, stretch, dorigin):
        motion = gen(latent(zp), space.scale_goals(goals0 + dg))
        motion = retarget_batch(motion, lengths)
        pos = ((u_t - shift[:, None]) / torch.exp(stretch)[:, None]).clamp(0, 1) * (frames - 1)
        i0 = pos.floor().long().clamp(0, frames - 2)
        frac = (pos - i0)[..., None, None]
        idx = i0[..., None, None].expand(-1, -1, N_JOINTS, 3)
        a = torch.gather(motion, 1, idx)
        c = torch.gather(motion, 1, idx + 1)
        return a * (1 - frac) + c * frac + dorigin[:, None, None, :]

    def data_term(pred, scale):
        r2 = ((pred - y_t) ** 2).sum(-1)
        rho = r2 / (r2 + scale ** 2)
        return (w_t * rho).sum((1, 2)) / w_t.sum((1, 2)).clamp_min(1e-6)

    def prior(zp, dg, shift, stretch, dorigin):
        z = latent(zp)
        lat = 0.0 if uniform else (z / std).pow(2).mean(-1)
        corr = ((dg / p.goal_sigma_m).pow(2).sum(-1) + (dorigin / p.origin_sigma_m).pow(2).sum(-1)
                + (shift / p.timing_sigma).pow(2) + (stretch / p.timing_sigma).pow(2))
        return p.latent_prior * lat + p.correction_prior * corr

    zeros = [torch.zeros(b, 6), torch.zeros(b), torch.zeros(b), torch.zeros(b, 3)]
    # The start: the best of `candidates` codes per take.
    rng = np.random.default_rng(p.seed)
    best_z = torch.zeros(b, model.latent_dim)
    best = torch.full((b,), float("inf"))
    with torch.no_grad():
        for _ in range(p.candidates):
            if uniform:
                zp = torch.as_tensor(np.arctanh(rng.uniform(-0.95, 0.95, (b, model.latent_dim))), dtype=torch.float32)
            else:
                zp = torch.as_tensor(rng.standard_normal((b, model.latent_dim)), dtype=torch.float32)
            loss = data_term(_predict_no_grad(predict, zp, zeros), p.scale_start_m) + prior(zp, *zeros)
            better = loss < best
            best = torch.where(better, loss, best)
            best_z[better] = zp[better]
    zp = best_z.clone().requires_grad_(True)
    dg, shift, stretch, dorigin = [t.clone().requires_grad_(True) for t in zeros]
    # The corrections are metres and fractions: a gentler step than the code's.
    opt = torch.optim.Adam([{"params": [zp]},
                            {"params": [dg, shift, stretch, dorigin], "lr": p.lr * 0.2}], lr=p.lr)
    half = max(p.steps // 2, 1)
    for step in range(p.steps):
        scale = p.scale_m + (p.scale_start_m - p.scale_m) * max(0.0, 1 - step / half)
        opt.zero_grad(set_to_none=True)
        pred = predict(zp, dg, shift, stretch, dorigin)
        loss = (data_term(pred, scale) + prior(zp, dg, shift, stretch, dorigin)).sum()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = predict(zp, dg, shift, stretch, dorigin).numpy().astype(np.float64)
        fitted_goals = (goals0 + dg).numpy().astype(np.float64)
    results = []
    for i, o in enumerate(obs):
        n = seg_len[i]
        body = pred[i, :n]
        d = np.linalg.norm(body - y[i, :n], axis=-1)
        inl = (w[i, :n] > 0) & (d < 2 * p.scale_m)
        residual = float((d * w[i, :n])[inl].sum() / max(w[i, :n][inl].sum(), 1e-9)) * 100
        results.append(FitResult(
            positions=o.frame.to_camera(body), residual_cm=round(residual, 3), goals=fitted_goals[i],
            goal_correction_cm=round(float(np.linalg.norm(dg[i].detach().numpy())) * 100, 3),
            timing_shift=round(float(shift[i].detach()), 5),
            timing_stretch=round(float(torch.exp(stretch[i].detach())), 5)))
    return results


def _predict_no_grad(predict, zp, zeros):
    """predict() for scoring start codes: the generator's autograd path under no_grad (its
    sampling path is a separate implementation of the same function)."""
    import torch
    with torch.no_grad():
        return predict(zp, *zeros)


def params_dict(params: FitParams) -> dict:
    return asdict(params)


__all__ = ["FitParams", "FitResult", "fit", "retarget_batch", "params_dict"]
