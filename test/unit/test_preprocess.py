"""Cleaning, range crop and voxel grid of the front end."""

import numpy as np
import pytest

from gpinet_ros.core.config import PreprocessConfig
from gpinet_ros.core.preprocess import preprocess, valid_points


def test_valid_points_drops_nan_inf_and_out_of_range(rng):
    pts = rng.uniform(-50, 50, size=(1000, 3))
    pts[::7, 0] = np.nan
    pts[::11, 1] = np.inf
    pts[::13, 2] = -np.inf
    finite = np.isfinite(pts).all(axis=1)
    r = np.linalg.norm(np.where(np.isfinite(pts), pts, 0.0), axis=1)
    out = valid_points(pts, 5.0, 40.0)
    expected = pts[finite & (r >= 5.0) & (r <= 40.0)]
    np.testing.assert_array_equal(out, expected)
    # no bound: every finite row, in order; float32 input comes back as float64
    out = valid_points(pts.astype(np.float32))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, pts[finite].astype(np.float32))


def test_valid_points_keeps_extra_columns_out_and_rejects_bad_shapes():
    xyzi = np.array([[1.0, 0.0, 0.0, 7.0], [np.nan, 0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(valid_points(xyzi), [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match='N x 3'):
        valid_points(np.zeros((5, 2)))


def test_preprocess_voxel_grid_and_clear_errors(rng):
    cfg = PreprocessConfig(voxel_size=0.5, min_range=0.0, max_range=0.0, min_points=10)
    pts = rng.uniform(0, 10, size=(20000, 3))
    out = preprocess(pts, cfg)
    keys = np.floor((out - pts.min(axis=0) + 0.25) / 0.5)  # Open3D: grid at min - voxel / 2
    assert len(np.unique(keys, axis=0)) == len(out) <= 21 ** 3   # one centroid per voxel
    with pytest.raises(ValueError, match='finite points within range'):
        preprocess(np.full((50, 3), np.nan), cfg)
    with pytest.raises(ValueError, match='max_points'):
        preprocess(pts, PreprocessConfig(max_points=100))
