"""Seeds and two-stage neural spatial matching (NSM), batched in torch.

The same functions serve the network-free estimator (spatial compatibility only, spectral
scores) and GPI-Net (learned scores for the seeds, learned features for the consensus sets).
Nothing here needs gradients: pass-1 residuals in GPI-Net are detached by design.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .geometry import apply_transform, kabsch, rotation_error_deg_torch


@dataclass
class NSMResult:
    hypotheses: Tensor      # (B, S, 4, 4) one pose per seed
    num_inliers: Tensor     # (B, S) correspondences under the inlier threshold per hypothesis
    transform: Tensor       # (B, 4, 4) the hypothesis with the most inliers
    inlier_mask: Tensor     # (B, N) bool, residual under the threshold for `transform`
    agreement: Tensor       # (B,) share of strong hypotheses that agree with the chosen one


def pairwise_distance(x: Tensor) -> Tensor:
    """Euclidean distances (B, N, 3) -> (B, N, N) by the matmul identity, after centring.

    The identity's float32 error grows with |x|^2, not with the distance: centring makes it
    the cloud's spread, not its range from the origin (a map far away). At an 80 m LiDAR
    spread that is under 0.5 mm at the 0.6 m compatibility scale, and 5x cheaper than the
    direct form, which matters because the N x N passes are memory-bound.
    """
    c = x - x.mean(dim=1, keepdim=True)
    d = torch.cdist(c, c, compute_mode='use_mm_for_euclid_dist')
    d.diagonal(dim1=-2, dim2=-1).zero_()        # exact self-distances (spectral_scores)
    return d


def spatial_compatibility(src: Tensor, tgt: Tensor, sigma_d: float,
                          d_src: Tensor | None = None) -> Tensor:
    """M_sc[i, j] = max(0, 1 - (|s_i - s_j| - |t_i - t_j|)^2 / sigma_d^2): (B, N, N).

    d_src: the source's pairwise distances when the caller already has them.
    """
    if d_src is None:
        d_src = pairwise_distance(src)
    diff = pairwise_distance(tgt).sub_(d_src)
    # in place: a fresh N x N tensor costs more in page faults than the arithmetic
    return diff.mul_(diff).mul_(-1.0 / sigma_d ** 2).add_(1.0).clamp_min_(0.0)


def leading_eigenvector(M: Tensor, iterations: int = 10, shift: float = 0.0) -> Tensor:
    """Power iteration on non-negative (..., n, n) matrices -> (..., n), unit norm, >= 0.

    `shift` iterates on M - shift * I without forming it (same eigenvectors).
    """
    v = torch.ones(M.shape[:-1], dtype=M.dtype, device=M.device)
    for _ in range(iterations):
        w = (M @ v.unsqueeze(-1)).squeeze(-1)
        v = (w - shift * v) if shift else w
        v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return v


def spectral_scores(M_sc: Tensor, iterations: int = 10, relative: bool = False) -> Tensor:
    """Network-free inlier scores: leading eigenvector of the compatibility graph (B, N);
    `relative`: scaled to a maximum of 1 per row (to set beside probabilities).

    The graph has no self-loops; M_sc's diagonal is exactly 1, so M_sc - I is that graph and
    no N x N copy is needed.
    """
    v = leading_eigenvector(M_sc, iterations, shift=1.0)
    return v / v.amax(dim=1, keepdim=True).clamp_min(1e-12) if relative else v


def select_seeds(scores: Tensor, src: Tensor, radius: float, ratio: float, max_seeds: int,
                 nms: bool = True, d_src: Tensor | None = None) -> Tensor:
    """Indices (B, S) of seeds: local maxima of the score within `radius` in the source,
    then the best `ratio` of N (at most max_seeds). Without `nms`: plain top-k (training).

    When fewer local maxima exist than S, the remaining slots take the best non-maxima so
    the batch keeps a fixed shape.
    """
    B, N = scores.shape
    num = max(1, min(max_seeds, int(round(N * ratio)), N))
    if not nms:
        return scores.topk(num, dim=1).indices
    # Peaks are tested among the best-scored candidates first: when those hold `num` peaks,
    # they are the best `num` peaks overall (any other peak scores lower), so the result is
    # the same as testing all N, for a fraction of the N x N work.
    cand, is_peak = _peaks(scores, src, d_src, radius, min(N, 4 * num))
    if int(is_peak.sum(1).min()) < num and cand.shape[1] < N:
        cand, is_peak = _peaks(scores, src, d_src, radius, N)
    top = scores.gather(1, cand)
    ranked = top + is_peak.to(scores.dtype) * (scores.abs().amax() + 1.0) * 2.0
    return cand.gather(1, ranked.topk(num, dim=1).indices)


def _peaks(scores: Tensor, src: Tensor, d_src: Tensor | None, radius: float,
           count: int) -> tuple[Tensor, Tensor]:
    """The `count` best-scored indices (B, C) and whether each is a local maximum (B, C).

    Without d_src only the candidates' rows of the distance matrix are computed.
    """
    B, N = scores.shape
    cand = scores.topk(count, dim=1).indices
    if d_src is None:
        c = src - src.mean(dim=1, keepdim=True)             # as in pairwise_distance
        rows = torch.cdist(_gather_rows(c, cand.unsqueeze(1)).squeeze(1), c,
                           compute_mode='use_mm_for_euclid_dist')           # (B, C, N)
    else:
        rows = d_src.gather(1, cand.unsqueeze(-1).expand(-1, -1, N))        # (B, C, N)
    others = scores.unsqueeze(1).expand(-1, count, -1)
    neighbour_best = torch.where(rows < radius, others, float('-inf')).amax(dim=2)
    return cand, scores.gather(1, cand) >= neighbour_best


def _gather_rows(x: Tensor, idx: Tensor) -> Tensor:
    """x (B, N, D), idx (B, S, K) -> (B, S, K, D)."""
    B, S, K = idx.shape
    flat = idx.reshape(B, S * K, 1).expand(-1, -1, x.shape[-1])
    return x.gather(1, flat).reshape(B, S, K, x.shape[-1])


def residuals(T: Tensor, src: Tensor, tgt: Tensor) -> Tensor:
    """|T src - tgt| for (..., 4, 4) poses and (..., N, 3) points: (..., N)."""
    return (apply_transform(T, src) - tgt).norm(dim=-1)


@torch.no_grad()
def two_stage_nsm(src: Tensor, tgt: Tensor, scores: Tensor, seeds: Tensor,
                  feats: Tensor | None = None, feat_sigma: float = 1.0, k1: int = 30,
                  k2: int = 20, inlier_threshold: float = 0.1, sigma_d: float = 0.1,
                  power_iterations: int = 10, M_sc: Tensor | None = None) -> NSMResult:
    """One hypothesis per seed from its consensus set; pick the one with the most inliers.

    src, tgt: (B, N, 3); scores: (B, N); seeds: (B, S); feats: (B, N, C) L2-normalised or None.
    Stage 1 collects k1 neighbours of each seed (feature space when feats is given, otherwise
    the most spatially compatible); stage 2 keeps the k2 with the highest second-order
    compatibility to the seed; the set's leading eigenvector weights a Kabsch fit.
    """
    B, N, _ = src.shape
    k1 = min(k1, N)
    k2 = min(k2, k1)
    if M_sc is None:
        M_sc = spatial_compatibility(src, tgt, sigma_d)
    seed_rows = M_sc.gather(1, seeds.unsqueeze(-1).expand(-1, -1, N))   # (B, S, N)
    if feats is not None:
        seed_feats = feats.gather(1, seeds.unsqueeze(-1).expand(-1, -1, feats.shape[-1]))
        affinity = seed_feats @ feats.transpose(1, 2)                   # (B, S, N) cosine
    else:
        affinity = seed_rows
    # The seed itself ranks first (self-affinity is maximal), so each set contains its seed.
    affinity = affinity.scatter(2, seeds.unsqueeze(-1), float('inf'))
    set_idx = affinity.topk(k1, dim=2).indices                          # (B, S, k1)

    set_src, set_tgt = _gather_rows(src, set_idx), _gather_rows(tgt, set_idx)
    Ms = spatial_compatibility(set_src.flatten(0, 1), set_tgt.flatten(0, 1), sigma_d)
    M = Ms
    if feats is not None:
        F = _gather_rows(feats, set_idx).flatten(0, 1)                  # (B*S, k1, C)
        Mf = (1.0 - (1.0 - F @ F.transpose(1, 2)) / feat_sigma ** 2).clamp_min(0.0)
        M = Mf * Ms
    # Stage 2: second-order compatibility of every member with the seed (row 0 of M M).
    second = (M[:, :1, :] @ M).squeeze(1) * M[:, 0, :]                  # (B*S, k1)
    keep = second.topk(k2, dim=1).indices                               # (B*S, k2)
    idx2 = keep.unsqueeze(-1)
    s2 = set_src.flatten(0, 1).gather(1, idx2.expand(-1, -1, 3))
    t2 = set_tgt.flatten(0, 1).gather(1, idx2.expand(-1, -1, 3))
    Ms2 = Ms.gather(1, idx2.expand(-1, -1, k1)).gather(2, keep.unsqueeze(1).expand(-1, k2, -1))
    Ms2.diagonal(dim1=-2, dim2=-1).zero_()
    w = leading_eigenvector(Ms2, power_iterations)
    hyps = kabsch(s2, t2, w).reshape(B, -1, 4, 4)                       # (B, S, 4, 4)

    res = residuals(hyps, src.unsqueeze(1), tgt.unsqueeze(1))           # (B, S, N), no copies
    inl = res < inlier_threshold
    counts = inl.sum(dim=2)                                             # (B, S)
    best = counts.argmax(dim=1)
    ar = torch.arange(B, device=src.device)
    transform = hyps[ar, best]
    mask = inl[ar, best]
    return NSMResult(hyps, counts, transform, mask,
                     hypothesis_agreement(hyps, counts, best, inlier_threshold))


def hypothesis_agreement(hyps: Tensor, counts: Tensor, best: Tensor, threshold: float) -> Tensor:
    """Among hypotheses with at least half the best's support, the share that agree with it
    (relative rotation < 5 degrees, relative translation < the inlier threshold). Symmetric or
    degenerate scenes produce strong rival hypotheses and score low."""
    B = hyps.shape[0]
    ar = torch.arange(B, device=hyps.device)
    T_best = hyps[ar, best]                                             # (B, 4, 4)
    close = (rotation_error_deg_torch(T_best[:, None, :3, :3], hyps[..., :3, :3]) < 5.0) & (
        (hyps[..., :3, 3] - T_best[:, None, :3, 3]).norm(dim=-1) < threshold)
    strong = counts * 2 >= counts[ar, best].unsqueeze(1)
    return (close & strong).sum(1).to(torch.float32) / strong.sum(1).clamp_min(1)


@torch.no_grad()
def refine_pose(src: Tensor, tgt: Tensor, T: Tensor, inlier_threshold: float,
                iterations: int = 20) -> tuple[Tensor, Tensor]:
    """Iteratively re-weighted Kabsch on the inliers, weights 1 / (1 + (r / tau)^2).

    Returns (T (B, 4, 4), inlier mask (B, N)); stops early once the inlier set is stable.
    """
    mask = residuals(T, src, tgt) < inlier_threshold
    for _ in range(iterations):
        if int(mask.sum(dim=1).min()) < 3:
            break
        r = residuals(T, src, tgt)
        w = mask.to(src.dtype) / (1.0 + (r / inlier_threshold) ** 2)
        T = kabsch(src, tgt, w)
        new_mask = residuals(T, src, tgt) < inlier_threshold
        if torch.equal(new_mask, mask):
            break
        mask = new_mask
    return T, mask
