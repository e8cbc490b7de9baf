"""Labelled pairs per sensor class (learning/sensor_sets.py): deterministic, split by seed,
labelled with a true pose that maps source into target."""

import itertools

import numpy as np
import pytest

from gpinet_ros.core.geometry import transform_points
from gpinet_ros.learning.sensor_sets import CLASSES, MOTIONS, _pair, sensor_pairs


def _first(name, split):
    return next(iter(sensor_pairs(name, split, real=False)))


def test_same_split_same_pairs_other_split_other_pairs():
    a, b = _first('spin16', 'test'), _first('spin16', 'test')
    np.testing.assert_array_equal(a.src, b.src)
    np.testing.assert_array_equal(a.T_target_source, b.T_target_source)
    c = _first('spin16', 'calib')
    assert len(c.src) != len(a.src) or not np.array_equal(c.src, a.src)


def test_walking_pose_moves_as_far_as_the_motion_says():
    cls, walk = CLASSES['depth_frame'], MOTIONS['walk']
    found = _pair(cls, walk, 'room', 123)
    assert found is not None
    src, tgt, T, overlap = found
    assert overlap >= 0.1 and len(src) >= 1000
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(walk.speed * walk.gap[0], rel=0.2)


def test_positive_truth_maps_the_source_onto_the_target():
    import small_gicp

    pair = _first('spin32', 'test')
    moved = transform_points(pair.T_target_source, pair.src[::20])
    tree = small_gicp.KdTree(small_gicp.PointCloud(pair.tgt), num_threads=1)
    _, sq = tree.batch_knn_search(moved, 1, num_threads=1)
    assert np.median(np.sqrt(sq[:, 0])) < 0.3          # noisy 32-beam returns, 0.75 m apart


def test_unknown_class_or_split_is_an_error():
    with pytest.raises(ValueError, match='sensor class'):
        list(itertools.islice(sensor_pairs('sonar', 'test'), 1))
    with pytest.raises(ValueError, match='split'):
        list(itertools.islice(sensor_pairs('spin16', 'fresh'), 1))
