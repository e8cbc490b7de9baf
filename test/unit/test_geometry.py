import numpy as np
import torch

from gpinet_ros.core.geometry import (inlier_labels, inlier_labels_torch, invert, kabsch,
                                      make_transform, pose_errors, pose_errors_torch,
                                      rotation_about_random_axis, rotation_error_deg,
                                      transform_points, uniform_rotation)


def _random_T(rng):
    return make_transform(rotation_about_random_axis(rng), rng.uniform(-5, 5, 3))


def test_kabsch_exact_on_noiseless_data(rng):
    for _ in range(5):
        T = _random_T(rng)
        src = rng.normal(size=(50, 3))
        tgt = transform_points(T, src)
        est = kabsch(torch.tensor(src)[None], torch.tensor(tgt)[None])[0].numpy()
        np.testing.assert_allclose(est, T, atol=1e-9)


def test_kabsch_never_returns_a_reflection(rng):
    # A mirrored target: the best proper rotation, not the reflection, must come back.
    src = rng.normal(size=(40, 3))
    tgt = src * np.array([1.0, 1.0, -1.0])
    est = kabsch(torch.tensor(src)[None], torch.tensor(tgt)[None])[0].numpy()
    assert np.isclose(np.linalg.det(est[:3, :3]), 1.0)
    np.testing.assert_allclose(est[:3, :3] @ est[:3, :3].T, np.eye(3), atol=1e-9)


def test_kabsch_planar_points_no_flip(rng):
    # Coplanar points make one singular value zero: the sign fix must still give det +1
    # and the exact pose.
    T = _random_T(rng)
    src = np.c_[rng.normal(size=(30, 2)), np.zeros(30)]
    est = kabsch(torch.tensor(src)[None], torch.tensor(transform_points(T, src))[None])[0]
    np.testing.assert_allclose(est.numpy(), T, atol=1e-8)


def test_weighted_kabsch_ignores_zero_weight_outliers(rng):
    T = _random_T(rng)
    src = rng.normal(size=(60, 3))
    tgt = transform_points(T, src)
    tgt[:20] += rng.normal(scale=3.0, size=(20, 3))
    w = torch.ones(1, 60, dtype=torch.float64)
    w[0, :20] = 0
    est = kabsch(torch.tensor(src)[None], torch.tensor(tgt)[None], w)[0].numpy()
    np.testing.assert_allclose(est, T, atol=1e-9)


def test_batched_kabsch_matches_single(rng):
    Ts = [_random_T(rng) for _ in range(4)]
    src = rng.normal(size=(4, 30, 3))
    tgt = np.stack([transform_points(T, s) for T, s in zip(Ts, src)])
    est = kabsch(torch.tensor(src), torch.tensor(tgt)).numpy()
    np.testing.assert_allclose(est, np.stack(Ts), atol=1e-9)


def test_errors_and_inverse(rng):
    T = _random_T(rng)
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)
    assert pose_errors(T, T) == (0.0, 0.0)
    R90 = rotation_about_random_axis(rng, axis=np.array([0, 0, 1.0]), max_angle_deg=0.0)
    assert rotation_error_deg(R90, np.eye(3)) < 1e-6
    Rz = make_transform(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))
    assert abs(pose_errors(Rz, np.eye(4))[0] - 90.0) < 1e-9


def test_torch_pose_errors_and_labels_match_numpy(rng):
    Ts = np.stack([_random_T(rng) for _ in range(6)])
    T_gt = np.stack([_random_T(rng) for _ in range(6)])
    Ts[2, 0, 1] = np.nan                                    # a failed estimate
    re, te = pose_errors_torch(torch.tensor(Ts), torch.tensor(T_gt))
    expected = np.array([pose_errors(a, b) for a, b in zip(Ts, T_gt)])
    assert np.isinf(expected[2]).all() and torch.isinf(re[2]) and torch.isinf(te[2])
    np.testing.assert_allclose(re.numpy(), expected[:, 0], atol=1e-6)
    np.testing.assert_allclose(te.numpy(), expected[:, 1], atol=1e-12)

    src = rng.uniform(-3, 3, (4, 200, 3))
    tgt = src + rng.normal(0, 0.08, src.shape)
    corr = np.concatenate([src, tgt], axis=-1)
    T_id = np.tile(np.eye(4), (4, 1, 1))
    labels = inlier_labels_torch(torch.tensor(corr), torch.tensor(T_id), 0.1).numpy()
    for b in range(4):
        np.testing.assert_array_equal(labels[b] > 0.5, inlier_labels(corr[b], T_id[b], 0.1))
    assert 0.1 < labels.mean() < 0.9                        # both kinds of label occur


def test_rotation_samplers_draw_what_they_are_named_for():
    # Uniform on SO(3): E[trace R] = 0. An angle uniform in [-180, 180] about a random axis:
    # E[trace R] = 1 + 2 E[cos angle] = 1. Both give proper rotations.
    rng = np.random.default_rng(3)
    uni = np.stack([uniform_rotation(rng) for _ in range(4000)])
    axis = np.stack([rotation_about_random_axis(rng, 180.0) for _ in range(4000)])
    for Rs in (uni, axis):
        np.testing.assert_allclose(Rs @ Rs.transpose(0, 2, 1), np.broadcast_to(np.eye(3),
                                   Rs.shape), atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-9)
    assert abs(np.trace(uni, axis1=1, axis2=2).mean()) < 0.08
    assert abs(np.trace(axis, axis1=1, axis2=2).mean() - 1.0) < 0.08
    small = [rotation_error_deg(rotation_about_random_axis(rng, 10.0), np.eye(3))
             for _ in range(200)]
    assert max(small) <= 10.0 + 1e-9 and max(small) > 8.0


def test_refine_num_threads_zero_means_all_cores():
    import os

    from gpinet_ros.core.refine import worker_threads

    assert worker_threads(3) == 3
    assert worker_threads(0) == len(os.sched_getaffinity(0)) >= 1


def test_pose_errors_many_is_pose_errors_per_row():
    from gpinet_ros.core.geometry import axis_angle_matrix, pose_errors, pose_errors_many

    rng = np.random.default_rng(5)
    Ts = np.tile(np.eye(4), (20, 1, 1))
    for T in Ts:
        axis = rng.normal(size=3)
        T[:3, :3] = axis_angle_matrix(axis / np.linalg.norm(axis), rng.uniform(0, np.pi))
        T[:3, 3] = rng.normal(size=3)
    Ts[4, 1, 2] = np.inf
    re, te = pose_errors_many(Ts, Ts[0])
    expected = np.array([pose_errors(T, Ts[0]) for T in Ts])
    np.testing.assert_allclose(re, expected[:, 0], atol=1e-6)
    np.testing.assert_allclose(te, expected[:, 1])
    assert np.isinf(re[4]) and np.isinf(te[4])
