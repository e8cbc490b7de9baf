"""Putative correspondences: nearest neighbours in L2-normalised FPFH space."""

from __future__ import annotations

import numpy as np

from .features import CloudFeatures


def nearest_descriptor(query: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Index into `reference` of each query row's nearest neighbour (unit rows: max dot)."""
    import torch

    # On unit vectors |a - b|^2 = 2 - 2 a.b, so the nearest is the largest dot product; one
    # matmul beats a KD-tree in 33 dimensions at these sizes.
    q = torch.from_numpy(np.ascontiguousarray(query, dtype=np.float32))
    r = torch.from_numpy(np.ascontiguousarray(reference, dtype=np.float32))
    return (q @ r.T).argmax(dim=1).numpy()


def match_features(src: CloudFeatures, tgt: CloudFeatures, mutual: bool = False) -> np.ndarray:
    """(K, 2) int64 pairs [src keypoint row, tgt keypoint row].

    One-directional (every source keypoint keeps its nearest target descriptor) unless
    `mutual`, which keeps only pairs that are each other's nearest neighbour.
    """
    if len(src.fpfh) == 0 or len(tgt.fpfh) == 0:
        raise ValueError('cannot match: a cloud has no keypoints')
    fwd = nearest_descriptor(src.fpfh, tgt.fpfh)
    rows = np.arange(len(fwd))
    if mutual:
        back = nearest_descriptor(tgt.fpfh, src.fpfh)
        rows = rows[back[fwd] == rows]
    return np.stack([rows, fwd[rows]], axis=1).astype(np.int64)


def correspondence_xyz(src: CloudFeatures, tgt: CloudFeatures, pairs: np.ndarray) -> np.ndarray:
    """(K, 6) float32 [src xyz | tgt xyz] for pairs from match_features."""
    src_xyz = src.keypoint_xyz[pairs[:, 0]]
    tgt_xyz = tgt.keypoint_xyz[pairs[:, 1]]
    return np.concatenate([src_xyz, tgt_xyz], axis=1).astype(np.float32)


# Display colours (RGBA, 0..1) of correspondences under a pose, shared by the RViz markers
# (ros/markers.py) and the figures (offline/plots.py) so that both read the same: inliers green,
# outliers red; every correspondence of a rejected result orange.
INLIER_RGBA = (0.1, 0.9, 0.1, 0.9)
OUTLIER_RGBA = (0.9, 0.1, 0.1, 0.5)
REJECTED_RGBA = (1.0, 0.6, 0.0, 0.6)


def evenly_spaced(idx: np.ndarray, cap: int) -> np.ndarray:
    """At most ``cap`` evenly spaced entries of idx (deterministic: a display does not
    flicker from one result to the next)."""
    if len(idx) <= cap:
        return idx
    return idx[np.linspace(0, len(idx) - 1, cap).round().astype(int)]
