import numpy as np
import torch

from gpinet_ros.core.config import NSMConfig
from gpinet_ros.core.geometry import make_transform, pose_errors, random_rotation, transform_points
from gpinet_ros.core.nsm import select_seeds, spatial_compatibility
from gpinet_ros.core.pipeline import estimate_pose


def structured_correspondences(rng, n=1000, inlier_ratio=0.05, group=30, noise=0.01):
    """Inliers under T plus outliers that are themselves rigidly consistent in groups (the
    repeated-structure failure of FPFH), plus uniform ones: harder than random outliers."""
    T = make_transform(random_rotation(rng), rng.uniform(-2, 2, 3))
    n_in = int(n * inlier_ratio)
    src = rng.uniform(-3, 3, size=(n, 3))
    tgt = np.empty_like(src)
    tgt[:n_in] = transform_points(T, src[:n_in]) + rng.normal(scale=noise, size=(n_in, 3))
    i = n_in
    while i + group <= n * 0.6:            # 60% of all: groups of mutually consistent outliers
        T_other = make_transform(random_rotation(rng), rng.uniform(-2, 2, 3))
        tgt[i:i + group] = transform_points(T_other, src[i:i + group])
        i += group
    tgt[i:] = rng.uniform(-3, 3, size=(n - i, 3))
    perm = rng.permutation(n)
    labels = np.zeros(n, bool)
    labels[:n_in] = True
    return np.c_[src, tgt][perm].astype(np.float32), labels[perm], T, group


def test_nsm_recovers_pose_with_95_percent_structured_outliers(rng):
    cfg = NSMConfig(inlier_threshold=0.1, sigma_d=0.1)
    for _ in range(3):
        corr, labels, T, group = structured_correspondences(rng)
        assert labels.sum() > group        # the true pose has the largest consensus
        est = estimate_pose(corr, cfg)
        re, te = pose_errors(est.transform, T)
        assert re < 1.0 and te < 0.05, (re, te)
        precision = (est.inlier_mask & labels).sum() / est.inlier_mask.sum()
        recall = (est.inlier_mask & labels).sum() / labels.sum()
        assert precision > 0.9 and recall > 0.9


def test_nsm_fails_softly_on_pure_outliers(rng):
    corr = rng.uniform(-3, 3, size=(500, 6)).astype(np.float32)
    est = estimate_pose(corr, NSMConfig())
    assert est.inlier_mask.sum() < 15      # nothing consistent to find: few inliers reported


def test_spatial_compatibility_properties(rng):
    src = torch.tensor(rng.normal(size=(1, 50, 3)), dtype=torch.float32)
    M = spatial_compatibility(src, src + 1.0, sigma_d=0.1)
    assert torch.allclose(M, torch.ones_like(M), atol=1e-4)     # a rigid copy: all compatible
    M2 = spatial_compatibility(src, src * 3.0, sigma_d=0.1)
    assert (M2 >= 0).all() and (M2 <= 1).all() and M2.mean() < 0.5


def test_seed_nms_spreads_seeds(rng):
    src = torch.tensor(rng.uniform(0, 10, size=(1, 400, 3)), dtype=torch.float32)
    scores = torch.rand(1, 400)
    seeds = select_seeds(scores, src, radius=2.0, ratio=0.05, max_seeds=20, nms=True)
    top = select_seeds(scores, src, radius=2.0, ratio=0.05, max_seeds=20, nms=False)
    assert seeds.shape == top.shape == (1, 20)
    # The best-scored point is always a local maximum, hence a seed.
    assert int(scores.argmax()) in seeds[0].tolist()
    d = torch.cdist(src[0, seeds[0]], src[0, seeds[0]])
    d_top = torch.cdist(src[0, top[0]], src[0, top[0]])
    assert d[d > 0].min() >= d_top[d_top > 0].min()
