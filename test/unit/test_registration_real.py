"""Network-free pipeline on the bundled real scans, against their ground truth / reference."""

import numpy as np
import pytest

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.geometry import (invert, make_transform, pose_errors,
                                      rotation_about_random_axis, transform_points)
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.profiles import success_thresholds
from shapes import DEGENERATE

INDOOR = success_thresholds('indoor')     # degrees, metres: the 3DMatch protocol
OUTDOOR = success_thresholds('outdoor')   # the KITTI protocol


def _check(result, T_gt, bounds):
    re, te = result.errors(T_gt)
    assert result.success, result.message
    assert re < bounds[0] and te < bounds[1], (re, te, result.message)


def test_3dmatch_pair(indoor, threedmatch_pair):
    src, tgt, T = threedmatch_pair
    _check(indoor.register(src, tgt), T, INDOOR)


@pytest.mark.parametrize('seed', [0, 1])
def test_3dmatch_pair_after_random_rotation(indoor, threedmatch_pair, seed):
    # Rotating the source about all axes by R changes the truth to T R^-1: a rotation-
    # invariant front end plus NSM must not care.
    src, tgt, T = threedmatch_pair
    R = make_transform(rotation_about_random_axis(np.random.default_rng(seed)))
    _check(indoor.register(transform_points(R, src), tgt), T @ invert(R), INDOOR)


def test_kitti_consecutive_pairs(outdoor, kitti_scans):
    scans, ref = kitti_scans
    for j in range(1, len(scans)):
        _check(outdoor.register(scans[j], scans[j - 1]), ref[f'{j}_to_{j - 1}'], OUTDOOR)


@pytest.mark.parametrize('seed', [0, 1])
def test_kitti_pair_after_yaw_up_to_180(outdoor, kitti_scans, seed):
    scans, ref = kitti_scans
    rng = np.random.default_rng(seed)
    R = make_transform(rotation_about_random_axis(rng, 180.0, axis=np.array([0.0, 0.0, 1.0])))
    j = 1 + seed * 2
    _check(outdoor.register(transform_points(R, scans[j]), scans[j - 1]),
           ref[f'{j}_to_{j - 1}'] @ invert(R), OUTDOOR)


def test_kitti_two_scans_apart_reuses_no_state(outdoor, kitti_scans):
    scans, ref = kitti_scans
    T = ref['1_to_0'] @ ref['2_to_1']
    _check(outdoor.register(scans[2], scans[0]), T, OUTDOOR)


def test_identical_clouds_give_identity_with_high_confidence(indoor, threedmatch_pair):
    src = threedmatch_pair[0]
    result = indoor.register(src, src)
    assert result.success and result.inlier_ratio > 0.9 and result.agreement > 0.9
    np.testing.assert_allclose(result.transform, np.eye(4), atol=1e-3)


def test_per_stage_timings_reported(indoor, threedmatch_pair):
    import time

    src, tgt, _ = threedmatch_pair
    t0 = time.perf_counter()
    t = indoor.register(src, tgt).timings_ms
    wall_ms = 1e3 * (time.perf_counter() - t0)
    for stage in ('src_preprocess', 'src_normals', 'src_fpfh', 'tgt_preprocess', 'tgt_normals',
                  'tgt_fpfh', 'match', 'estimate', 'icp'):
        assert t[stage] > 0, stage                      # every stage ran and was timed
    assert t['total'] == pytest.approx(sum(v for k, v in t.items() if k != 'total'))
    # The stages are disjoint slices of the call: none counted twice. How much of the call they
    # cover depends on the machine's load; benchmarks/bench_pipeline.py reports it (untimed %).
    assert t['total'] <= wall_ms, (t, wall_ms)


@pytest.mark.parametrize('shape', sorted(DEGENERATE))
def test_degenerate_geometry_is_rejected_not_confident(indoor, shape):
    rng = np.random.default_rng(7)
    cloud = DEGENERATE[shape](rng)
    shifted = cloud + np.array([0.3, 0.1, 0.0])
    result = indoor.register(shifted, cloud)
    assert not result.success and 'degenerate' in result.message
    assert result.constraint < 0.05


@pytest.mark.parametrize('icp', ['gicp', 'vgicp', 'plane_icp'])
def test_icp_refines_a_perturbed_kitti_estimate(kitti_scans, icp):
    from gpinet_ros.core.config import with_overrides
    from gpinet_ros.core.refine import icp_refine

    scans, ref = kitti_scans
    reg = Registrator(with_overrides(profile_config('outdoor'), {'refine.icp': icp}))
    src, tgt = reg.features(scans[1]), reg.features(scans[0])
    T_ref = ref['1_to_0']
    T0 = make_transform(rotation_about_random_axis(np.random.default_rng(0), 1.0), T_ref[:3, 3] +
                        np.array([0.3, -0.2, 0.1])) @ make_transform(T_ref[:3, :3])
    T, ok = icp_refine(src.icp, tgt.icp, T0, reg.config.refine)
    re0, te0 = pose_errors(T0, T_ref)
    re, te = pose_errors(T, T_ref)
    assert ok and re < 0.3 and te < 0.1 and te < te0 / 3, (re, te, re0, te0)


def test_odometry_tracks_without_fpfh_and_registers_globally_at_start(outdoor, kitti_scans):
    from gpinet_ros.core.odometry import OdometryEstimator

    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    first = odo.update(scans[0], stamp=0.0)
    assert first.accepted and first.path == 'origin' and np.allclose(first.pose, np.eye(4))
    steps = [odo.update(s, stamp=0.1 * i) for i, s in enumerate(scans[1:4], 1)]
    assert [s.path for s in steps] == ['global', 'track', 'track']   # no motion yet at start
    assert 'src_fpfh' in steps[0].timings_ms
    assert not any('fpfh' in k for s in steps[1:] for k in s.timings_ms)   # tracking: no FPFH
    poses = [first.pose] + [s.pose for s in steps]
    for j in range(1, 4):
        re, te = pose_errors(invert(poses[j - 1]) @ poses[j], ref[f'{j}_to_{j - 1}'])
        assert re < 0.5 and te < 0.15, (j, re, te)
    # covariance from the ICP Hessian: positive, symmetric, growing along the trajectory
    for s in steps:
        assert np.allclose(s.covariance, s.covariance.T)
        assert (np.linalg.eigvalsh(s.step_covariance) > 0).all()
    assert np.trace(steps[-1].covariance) > np.trace(steps[0].covariance)
