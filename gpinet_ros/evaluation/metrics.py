"""Paper-protocol metrics (GPI-Net / PointDSC): RE, TE, success, RR, inlier precision/recall/F1.

RE = arccos((trace(R^T R_gt) - 1) / 2) in degrees, TE = |t - t_gt| in metres (core.geometry's
pose_errors: a non-finite estimate fails). A pair succeeds when RE < max_rotation_deg and
TE < max_translation_m (per profile, core/profiles.py: indoor 15 deg / 0.3 m, outdoor 5 deg /
0.6 m). RR is the share of successful pairs; mean RE/TE are taken over successful pairs only.
IP/IR/F1 compare the chosen hypothesis' inlier labels with the ground-truth labels
|T_gt p_src - p_tgt| < inlier threshold (core.geometry's inlier_labels) and are averaged over
all pairs (an empty denominator counts as 0, as in the released evaluation code).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import pose_errors


@dataclass(frozen=True)
class PairMetrics:
    """Metrics of one method on one pair."""

    re_deg: float
    te_m: float
    success: bool
    ip: float
    ir: float
    f1: float


def is_success(re_deg: float, te_m: float, max_rotation_deg: float,
               max_translation_m: float) -> bool:
    return bool(re_deg < max_rotation_deg and te_m < max_translation_m)


def inlier_scores(pred: np.ndarray, gt: np.ndarray) -> tuple[float, float, float]:
    """(precision, recall, F1) of predicted (K,) bool labels against ground-truth (K,) labels."""
    pred, gt = np.asarray(pred, dtype=bool), np.asarray(gt, dtype=bool)
    if pred.shape != gt.shape:
        raise ValueError(f'label shapes differ: predicted {pred.shape}, ground truth {gt.shape}')
    tp = float(np.count_nonzero(pred & gt))
    npred, ngt = float(np.count_nonzero(pred)), float(np.count_nonzero(gt))
    precision = tp / npred if npred else 0.0
    recall = tp / ngt if ngt else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return precision, recall, f1


def pair_metrics(T: np.ndarray, T_gt: np.ndarray, pred_inliers: np.ndarray,
                 gt_inliers: np.ndarray, max_rotation_deg: float,
                 max_translation_m: float) -> PairMetrics:
    """All metrics of one estimate on one pair."""
    re_deg, te_m = pose_errors(T, T_gt)
    ip, ir, f1 = inlier_scores(pred_inliers, gt_inliers)
    return PairMetrics(re_deg, te_m, is_success(re_deg, te_m, max_rotation_deg,
                                                max_translation_m), ip, ir, f1)


def summarize(rows: list[PairMetrics], times_s: list[float] | None = None) -> dict[str, float]:
    """{'RR', 'RE', 'TE', 'IP', 'IR', 'F1', 'time_s'} over pairs; NaN where undefined.

    RE/TE are means over successful pairs only; IP/IR/F1 means over all pairs; time_s the
    median seconds per pair.
    """
    nan = float('nan')
    if not rows:
        return {'RR': nan, 'RE': nan, 'TE': nan, 'IP': nan, 'IR': nan, 'F1': nan, 'time_s': nan}
    ok = [r for r in rows if r.success]
    return {
        'RR': len(ok) / len(rows),
        'RE': float(np.mean([r.re_deg for r in ok])) if ok else nan,
        'TE': float(np.mean([r.te_m for r in ok])) if ok else nan,
        'IP': float(np.mean([r.ip for r in rows])),
        'IR': float(np.mean([r.ir for r in rows])),
        'F1': float(np.mean([r.f1 for r in rows])),
        'time_s': float(np.median(times_s)) if times_s else nan,
    }


def calibration_scores(p: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """How well probabilities p (N,) predict outcomes y (N,, 0/1): Brier score, log loss,
    expected calibration error over 10 equal-width bins, and AUROC (ties count half; nan
    unless both outcomes occur). Lower is better for all but AUROC."""
    p, y = np.asarray(p, float), np.asarray(y, float)
    eps = 1e-6
    bins = np.minimum((p * 10).astype(int), 9)
    ece = sum(abs(p[bins == b].mean() - y[bins == b].mean()) * np.mean(bins == b)
              for b in range(10) if np.any(bins == b))
    pos, neg = p[y > 0.5], p[y < 0.5]
    auroc = (np.mean((pos[:, None] > neg[None]) + 0.5 * (pos[:, None] == neg[None]))
             if len(pos) and len(neg) else float('nan'))
    return {'brier': float(np.mean((p - y) ** 2)),
            'log_loss': float(-np.mean(y * np.log(p + eps) + (1 - y) * np.log(1 - p + eps))),
            'ece': float(ece), 'auroc': float(auroc)}
