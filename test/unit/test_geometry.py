import numpy as np
import torch

from gpinet_ros.core.geometry import (invert, kabsch, make_transform, pose_errors,
                                      random_rotation, rotation_error_deg, transform_points)


def _random_T(rng):
    return make_transform(random_rotation(rng), rng.uniform(-5, 5, 3))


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
    R90 = random_rotation(rng, axis=np.array([0, 0, 1.0]), max_angle_deg=0.0)
    assert rotation_error_deg(R90, np.eye(3)) < 1e-6
    Rz = make_transform(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))
    assert abs(pose_errors(Rz, np.eye(4))[0] - 90.0) < 1e-9
