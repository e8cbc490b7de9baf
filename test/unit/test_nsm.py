import numpy as np
import pytest
import torch

from gpinet_ros.core.config import NSMConfig
from gpinet_ros.core.geometry import (make_transform, pose_errors, rotation_about_random_axis,
                                      transform_points)
from gpinet_ros.core.nsm import (pairwise_distance, select_seeds, spatial_compatibility,
                                 spectral_scores)
from gpinet_ros.core.hypotheses import estimate_pose


def structured_correspondences(rng, n=1000, inlier_ratio=0.05, group=30, noise=0.01):
    """Inliers under T plus outliers that are themselves rigidly consistent in groups (the
    repeated-structure failure of FPFH), plus uniform ones: harder than random outliers."""
    T = make_transform(rotation_about_random_axis(rng), rng.uniform(-2, 2, 3))
    n_in = int(n * inlier_ratio)
    src = rng.uniform(-3, 3, size=(n, 3))
    tgt = np.empty_like(src)
    tgt[:n_in] = transform_points(T, src[:n_in]) + rng.normal(scale=noise, size=(n_in, 3))
    i = n_in
    while i + group <= n * 0.6:            # 60% of all: groups of mutually consistent outliers
        T_other = make_transform(rotation_about_random_axis(rng), rng.uniform(-2, 2, 3))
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


def _seeds_reference(scores, src, radius, num):
    """select_seeds written the slow way: every point tested for being a local maximum."""
    d = torch.cdist(src.double(), src.double())
    out = []
    for b in range(scores.shape[0]):
        s = scores[b]
        nb = torch.where(d[b] < radius, s.unsqueeze(0).expand(len(s), -1),
                         torch.tensor(float('-inf'))).amax(1)
        peak = s >= nb
        order = sorted(range(len(s)), key=lambda i: (not peak[i], -float(s[i])))
        out.append(sorted(order[:num]))
    return out


@pytest.mark.parametrize('given_distances', [False, True])   # rows computed or gathered
@pytest.mark.parametrize('radius', [0.5, 3.0, 50.0])   # 50 m: few peaks, the full-N fallback
def test_seed_selection_equals_testing_every_point(rng, radius, given_distances):
    src = torch.tensor(rng.uniform(0, 20, size=(2, 600, 3)), dtype=torch.float32)
    scores = torch.rand(2, 600, generator=torch.Generator().manual_seed(3))
    seeds = select_seeds(scores, src, radius=radius, ratio=0.1, max_seeds=40,
                         d_src=pairwise_distance(src) if given_distances else None)
    expected = _seeds_reference(scores, src, radius, 40)
    assert [sorted(row) for row in seeds.tolist()] == expected


def test_pairwise_distance_accurate_far_from_the_origin(rng):
    # a 160 m LiDAR-sized spread, 5 km from the origin (a map frame): centring keeps the
    # float32 matmul form within a millimetre at the compatibility scale
    x = rng.uniform(-80, 80, size=(1, 800, 3)) + np.array([5000.0, -3000.0, 20.0])
    d = pairwise_distance(torch.tensor(x, dtype=torch.float32)).double()
    exact = torch.cdist(torch.tensor(x), torch.tensor(x))
    assert torch.all(d.diagonal(dim1=-2, dim2=-1) == 0)
    err = (d - exact).abs()
    assert float(err[exact > 0.3].max()) < 1e-3
    assert float(err.max()) < 0.1


def test_spectral_scores_match_the_graph_without_self_loops(rng):
    src = torch.tensor(rng.normal(size=(1, 200, 3)), dtype=torch.float32)
    M = spatial_compatibility(src, src + 0.05 * torch.randn(1, 200, 3), sigma_d=0.1)
    A = M.clone()
    A.diagonal(dim1=-2, dim2=-1).zero_()
    expected = torch.linalg.eigh(A.double())[1][0, :, -1].abs()
    got = spectral_scores(M, iterations=100).double()[0]
    assert torch.allclose(got, expected, atol=1e-4)
