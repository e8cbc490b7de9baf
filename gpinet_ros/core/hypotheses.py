"""Pose hypotheses from correspondences, and how they relate to each other.

`estimate_pose` turns correspondences into one pose per seed (NSM) and the best of them after
IRLS; the rest of this module compares hypotheses: whether two poses are `distinct` (further
apart than the success thresholds), which hypotheses of an estimate are distinct from each
other (`distinct_order`), whether a distinct hypothesis is the same solution from another seed
(`same_mode`), how well the best hypothesis of another mode is supported (`score_gap`), and
where a repeating scene's twins of a pose would lie (`twin_starts`). core/decision.py reads
these; core/pipeline.py runs them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from .config import GPINetConfig, NSMConfig
from .geometry import inlier_labels, pose_errors, pose_errors_many
from .nsm import (pairwise_distance, refine_pose, select_seeds, spatial_compatibility,
                  spectral_scores, two_stage_nsm)
from .resources import share_path


class InlierScorer(Protocol):
    """The slot GPI-Net plugs into: per-correspondence scores (and features) for the NSM."""

    def score(self, corr: Tensor, m_sc: Tensor | None = None,
              sigma_d: float | None = None) -> tuple[Tensor, Tensor | None, float]:
        """corr (1, N, 6) -> (scores (1, N), L2-normalised feats (1, N, C) or None, sigma).

        m_sc: corr's spatial compatibility at sigma_d, offered for reuse (N x N is costly)."""


@dataclass(frozen=True)
class PoseEstimate:
    transform: np.ndarray       # (4, 4) float64 T_target_source, best hypothesis after IRLS
    inlier_mask: np.ndarray     # (K,) bool
    agreement: float
    hypotheses: np.ndarray      # (S, 4, 4) float64 T_target_source, one per seed, unrefined
    support: np.ndarray         # (S,) int64 inlier correspondences of each hypothesis


def estimate_pose(corr: np.ndarray, nsm: NSMConfig, scorer: InlierScorer | None = None,
                  device: str = 'cpu') -> PoseEstimate:
    """Seeds (NMS) -> two-stage NSM -> best hypothesis by inlier count -> IRLS refinement.

    With scorer None the seeds come from spectral scores of the spatial compatibility graph
    (network-free); with GPI-Net they come from its logits and the consensus sets from its
    learned features. Every seed's hypothesis is returned too (ambiguity, top-k, rivals).
    """
    with torch.inference_mode():
        c = torch.as_tensor(np.ascontiguousarray(corr), dtype=torch.float32,
                            device=device).unsqueeze(0)                     # (1, K, 6)
        src, tgt = c[..., :3], c[..., 3:]
        d_src = pairwise_distance(src)                                      # (1, K, K)
        M_sc = spatial_compatibility(src, tgt, nsm.sigma_d, d_src)
        feats, feat_sigma = None, 1.0
        if scorer is None:
            scores = spectral_scores(M_sc, nsm.power_iterations)
        else:
            scores, feats, feat_sigma = scorer.score(c, M_sc, nsm.sigma_d)
        seeds = select_seeds(scores, src, nsm.inlier_threshold, nsm.seed_ratio, nsm.max_seeds,
                             d_src=d_src)
        del d_src
        out = two_stage_nsm(src, tgt, scores, seeds, feats, feat_sigma, nsm.k1, nsm.k2,
                            nsm.inlier_threshold, nsm.sigma_d, nsm.power_iterations, M_sc)
        T, mask = refine_pose(src, tgt, out.transform, nsm.inlier_threshold,
                              nsm.refine_iterations)
    return PoseEstimate(T[0].double().cpu().numpy(), mask[0].cpu().numpy(),
                        float(out.agreement[0]), out.hypotheses[0].double().cpu().numpy(),
                        out.num_inliers[0].cpu().numpy().astype(np.int64))


def refine_hypothesis(corr: np.ndarray, T: np.ndarray, nsm: NSMConfig) -> np.ndarray:
    """IRLS refinement (nsm.refine_pose) of one hypothesis on the correspondences."""
    with torch.inference_mode():
        c = torch.as_tensor(np.ascontiguousarray(corr), dtype=torch.float32).unsqueeze(0)
        T0 = torch.as_tensor(T, dtype=torch.float32).unsqueeze(0)
        T1, _ = refine_pose(c[..., :3], c[..., 3:], T0, nsm.inlier_threshold,
                            nsm.refine_iterations)
    return T1[0].double().numpy()


# Twins of a pose in a repeating scene (shelves, a colonnade, the bays of a car park): the
# scene repeats along the translations its surfaces constrain least, so ICP started that many
# overlap radii away along the two weakest ones, both ways, reaches the next repeat. The
# FPFH hypotheses need not contain it: a narrow view of a repeat has as much support one bay
# over as here.
TWIN_SHIFT_RADII = (4.0, 8.0)
TWIN_DIRECTIONS = 2


def twin_starts(T: np.ndarray, tgt_normals: np.ndarray, overlap_radius: float) -> np.ndarray:
    """(2 x TWIN_DIRECTIONS x len(TWIN_SHIFT_RADII), 4, 4) ICP starts for twins of T: T moved
    in the target frame along the least constrained translations of the target's normals."""
    _, vectors = np.linalg.eigh(tgt_normals.T @ tgt_normals)
    out = []
    for e in vectors.T[:TWIN_DIRECTIONS]:
        for k in TWIN_SHIFT_RADII:
            for sign in (1.0, -1.0):
                S = np.array(T, dtype=np.float64)
                S[:3, 3] += sign * k * overlap_radius * e
                out.append(S)
    return np.stack(out)


def distinct(T_a: np.ndarray, T_b: np.ndarray, max_deg: float, max_m: float) -> bool:
    """Poses further apart than the success thresholds (either error)."""
    d_rot, d_trans = pose_errors(T_a, T_b)
    return d_rot > max_deg or d_trans > max_m


def distinct_mask(hyps: np.ndarray, T: np.ndarray, max_deg: float, max_m: float) -> np.ndarray:
    """(H,) bool: which of (H, 4, 4) poses are `distinct` from T, in one vectorised pass (a
    non-finite pose counts as distinct, as pose_errors makes it infinitely far)."""
    d_rot, d_trans = pose_errors_many(hyps, T)
    with np.errstate(invalid='ignore'):
        return ~((d_rot <= max_deg) & (d_trans <= max_m))


def distinct_order(hyps: np.ndarray, support: np.ndarray, max_deg: float,
                   max_m: float) -> list[int]:
    """Hypothesis indices by support, keeping only those distinct from every kept one."""
    kept: list[int] = []
    free = np.ones(len(hyps), bool)             # not near any kept hypothesis yet
    for i in np.argsort(-support, kind='stable'):
        if support[i] <= 0:
            break
        if free[i]:
            kept.append(int(i))
            free &= distinct_mask(hyps, hyps[i], max_deg, max_m)
    return kept


def same_mode(corr: np.ndarray, T: np.ndarray, chosen_mask: np.ndarray, threshold: float,
              share: float) -> bool:
    """Whether at least `share` of hypothesis T's inliers are inliers of the chosen pose too
    (share 0: never). Such a hypothesis is the chosen solution reached from another seed, a
    few degrees or decimetres off, which ICP brings back onto it: it rests on the same
    correspondences. A rival solution of a symmetric or repetitive scene rests on other
    correspondences, as a different rigid motion explains a different subset of them (for
    example synthetic room/748: its best distinct hypothesis shares 42 of its 57 inliers with
    the chosen pose, the true pose 3 of 33)."""
    mine = inlier_labels(corr, T, threshold)
    n = int(mine.sum())
    return share > 0 and n > 0 and int((mine & chosen_mask).sum()) >= share * n


def score_gap(est: PoseEstimate, corr: np.ndarray, T: np.ndarray, chosen_mask: np.ndarray,
              distinct_deg: float, distinct_m: float, same_mode_share: float,
              threshold: float) -> float:
    """1 - support of the best hypothesis of another mode (distinct from T beyond
    distinct_deg / distinct_m, and not same_mode at same_mode_share) / the best support:
    near 0 when another pose is about as well supported by other correspondences."""
    apart = (est.support > 0) & distinct_mask(est.hypotheses, T, distinct_deg, distinct_m)
    top = max(int(est.support.max()), 1)
    for i in np.flatnonzero(apart)[np.argsort(-est.support[apart], kind='stable')]:
        if not same_mode(corr, est.hypotheses[i], chosen_mask, threshold, same_mode_share):
            return 1.0 - float(est.support[i]) / top
    return 1.0


def load_scorer(config: GPINetConfig) -> InlierScorer | None:
    """The configured scorer: None for 'nsm', the GPI-Net weights for 'gpinet'.

    Unusable weights raise ValueError, or fall back to the network-free path when
    estimator.fallback_to_nsm is set (the caller reports `Registrator.fallback_reason`).
    """
    if config.estimator.method == 'nsm':
        return None
    from .model.weights import load_weights

    path = config.estimator.weights or str(share_path('weights', f'gpinet_{config.profile}.pt'))
    model = load_weights(path, device=config.estimator.device, config=config)
    return model.eval()
