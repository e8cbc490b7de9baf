"""core/odometry.py and core/deskew.py: covariance from the ICP Hessian, motion scaling,
deskewing, and the failure -> recovery path on the bundled KITTI clip."""

import numpy as np
import pytest

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.deskew import deskew, sweep_fraction
from gpinet_ros.core.geometry import axis_angle_matrix, invert, make_transform, pose_errors
from gpinet_ros.core.odometry import icp_covariance, OdometryEstimator, scale_motion
from gpinet_ros.core.pipeline import Registrator

Z = np.array([0.0, 0.0, 1.0])


def test_icp_covariance_is_sigma2_inverse_hessian_in_ros_order():
    # small_gicp's H is ordered (rx ry rz tx ty tz); nav_msgs wants (x y z rx ry rz)
    H = np.diag([100.0, 200.0, 400.0, 1.0, 2.0, 4.0])
    cov = icp_covariance(H, error=47.0, num_inliers=100)     # sigma^2 = 2 * 47 / 94 = 1
    assert np.allclose(np.diag(cov), [1.0, 0.5, 0.25, 0.01, 0.005, 0.0025], rtol=1e-6)
    # a direction the geometry leaves free gets a huge variance, not an exception
    H[3, 3] = 0.0
    assert icp_covariance(H, 47.0, 100)[0, 0] > 1e6


def test_scale_motion_doubles_rotation_and_translation():
    T = make_transform(axis_angle_matrix(Z, np.radians(3.0)), np.array([0.7, 0.1, 0.0]))
    T2 = scale_motion(T, 2.0)
    re, te = pose_errors(T2, make_transform(axis_angle_matrix(Z, np.radians(6.0)),
                                            np.array([1.4, 0.2, 0.0])))
    assert re < 1e-9 and te < 1e-12
    assert np.allclose(scale_motion(T, 0.0), np.eye(4))


def test_sweep_fraction_from_times_or_azimuth():
    pts = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 1e-9, 0], [0, -1.0, 0]])
    assert np.allclose(sweep_fraction(np.array([5.0, 6.0, 7.0, 9.0]), pts), [0, .25, .5, 1])
    s = sweep_fraction(None, pts)                          # clockwise, starting behind
    assert np.allclose(s, [0.5, 0.25, 0.0, 0.75], atol=1e-6)


def test_deskew_undoes_a_constant_twist_distortion(rng):
    """Points measured in the moving frame F(s) = (R(s theta), s t) relative to mid-sweep
    come back to the mid-sweep frame; the identity motion changes nothing."""
    mid = rng.uniform(-20, 20, (500, 3))
    s = rng.uniform(0, 1, 500)
    T = make_transform(axis_angle_matrix(Z, np.radians(4.0)), np.array([1.0, 0.2, 0.0]))
    measured = np.empty_like(mid)
    for i in range(len(mid)):
        F = make_transform(axis_angle_matrix(Z, np.radians(4.0) * (s[i] - 0.5)),
                           (s[i] - 0.5) * T[:3, 3])
        measured[i] = invert(F)[:3, :3] @ mid[i] + invert(F)[:3, 3]
    assert np.abs(deskew(measured, s, T) - mid).max() < 1e-9
    assert np.abs(measured - mid).max() > 0.3             # the distortion was real
    assert np.allclose(deskew(measured, s, np.eye(4)), measured)


def test_a_scan_that_verifies_neither_way_publishes_nothing_then_recovery(outdoor,
                                                                          kitti_scans, rng):
    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    odo.update(scans[0], 0.0)
    odo.update(scans[1], 0.1)
    before = odo.pose.copy()
    noise = rng.uniform(-30, 30, (20000, 3))               # no scene at all
    bad = odo.update(noise, 0.2)
    assert not bad.accepted and bad.path == 'failed' and 'nothing published' in bad.message
    assert np.allclose(bad.pose, before) and np.allclose(odo.pose, before)
    nxt = odo.update(scans[2], 0.3)                        # against scan 1, the last accepted
    assert nxt.accepted and nxt.path == 'recovered', nxt.message
    re, te = pose_errors(invert(before) @ nxt.pose, ref['2_to_1'])
    assert re < 0.5 and te < 0.15, (re, te)
    assert odo.update(scans[3], 0.4).path == 'track'


def test_stamp_not_after_the_last_accepted_scan_is_refused(outdoor, kitti_scans):
    odo = OdometryEstimator(outdoor)
    odo.update(kitti_scans[0][0], 5.0)
    with pytest.raises(ValueError, match='not after'):
        odo.update(kitti_scans[0][1], 5.0)


def test_global_every_reports_the_disagreement_of_both_paths(kitti_scans):
    from gpinet_ros.core.config import with_overrides

    reg = Registrator(with_overrides(profile_config('outdoor'), {'odometry.global_every': 1}))
    odo = OdometryEstimator(reg)
    steps = [odo.update(s, 0.1 * i) for i, s in enumerate(kitti_scans[0][:3])]
    assert steps[2].path == 'track' and steps[2].disagreement is not None
    deg, m = steps[2].disagreement
    assert deg < 0.5 and m < 0.15 and 'global check' in steps[2].message
    assert 'src_fpfh' in steps[2].timings_ms


def test_local_map_tracking_stays_within_the_reference(kitti_scans):
    from gpinet_ros.core.config import with_overrides

    scans, ref = kitti_scans
    reg = Registrator(with_overrides(profile_config('outdoor'), {'odometry.local_map_scans': 5}))
    odo = OdometryEstimator(reg)
    steps = [odo.update(s, 0.1 * i) for i, s in enumerate(scans[:4])]
    assert [s.path for s in steps] == ['origin', 'global', 'track', 'track']
    for j in (2, 3):
        re, te = pose_errors(invert(steps[j - 1].pose) @ steps[j].pose, ref[f'{j}_to_{j - 1}'])
        assert re < 0.5 and te < 0.15, (j, re, te)


def test_structure_of_sampled_rows_matches_the_whole_cloud(kitti_scans):
    from gpinet_ros.core.features import prepare_cloud

    cfg = profile_config('outdoor')
    a = prepare_cloud(kitti_scans[0][0], cfg)
    rows = np.arange(0, len(a.points), 7)
    part = a.structure_of(rows)
    assert (a.__dict__['_structure'] >= 0).sum() == len(rows)     # only those rows paid
    whole = prepare_cloud(kitti_scans[0][0], cfg).structure
    assert np.array_equal(part, whole[rows]) and 0.05 < whole.mean() < 0.95


@pytest.mark.parametrize('local_map_scans', [0, 10])
def test_prepare_next_builds_the_next_targets_maps_and_changes_no_pose(kitti_scans,
                                                                       local_map_scans):
    from gpinet_ros.core.config import with_overrides

    scans, _ = kitti_scans
    reg = Registrator(with_overrides(profile_config('outdoor'),
                                     {'odometry.local_map_scans': local_map_scans}))
    cfg = reg.config
    lazy, ahead = OdometryEstimator(reg), OdometryEstimator(reg)
    assert ahead.prepare_next() == 0.0                   # nothing accepted yet
    for i, s in enumerate(scans[:4]):
        a, b = lazy.update(s, 0.1 * i), ahead.update(s, 0.1 * i)
        ahead.prepare_next()
        prev = ahead._previous
        # the last scan's VGICP map is the tracking target only without a local map
        built = cfg.refine.voxel_resolution in prev.icp.voxel_maps
        assert built or local_map_scans, (i, built)
        assert prev.__dict__['_free_space'], i           # the free-space view, built ahead
        # the same decisions and poses (up to the thread-order noise of small_gicp's sums)
        re, te = pose_errors(a.pose, b.pose)
        assert a.path == b.path and re < 1e-3 and te < 1e-4, (i, a.path, re, te)
        if b.verification is not None:
            ma, mb = a.verification.measurements, b.verification.measurements
            assert ma.keys() == mb.keys()
            assert all(abs(ma[k] - mb[k]) <= 2e-3 * max(1.0, abs(ma[k])) for k in ma), (ma, mb)


def test_free_space_view_is_built_once_per_cloud_and_equals_the_direct_test(kitti_scans, rng):
    from gpinet_ros.core.features import prepare_cloud, range_image
    from gpinet_ros.core.verification import (FREE_SPACE_IMAGE_POINTS, FREE_SPACE_MARGIN_RADII,
                                              free_space_violation, prepare_free_space)

    cfg = profile_config('outdoor')
    tgt = prepare_cloud(kitti_scans[0][1], cfg)
    view = prepare_free_space(tgt, cfg)
    assert prepare_free_space(tgt, cfg) is view             # built once per cloud
    src = tgt.points[::5] + rng.normal(0.0, 0.5, (len(tgt.points[::5]), 3))
    margin = FREE_SPACE_MARGIN_RADII * cfg.acceptance.overlap_radius
    looked = src[tgt.sensor.looked(src)]
    step = -(-len(tgt.raw) // FREE_SPACE_IMAGE_POINTS)     # the image's stride sample
    direct = free_space_violation(looked @ view.frame.T,
                                  range_image(tgt.raw[::step] @ view.frame.T, view.bin_deg),
                                  view.bin_deg, margin)
    assert view.violation(src, margin) == direct and direct[1] > 0


def _forced_track(odo, transform, confidence):
    """Make the next first tracking of `odo` return `transform` as an accepted step at
    `confidence` (what an ICP stuck in a wrong minimum that verification lets through
    looks like); later trackings (second opinion, fallback) run for real."""
    from gpinet_ros.core.odometry import OdometryStep

    real, calls = odo._try_track, []

    def fake(current, prior, dt, timings, fresh=False):
        calls.append(1)
        if len(calls) > 1:
            return real(current, prior, dt, timings, fresh)
        return OdometryStep(odo.pose, True, 'track', 'forced', transform=transform, dt=dt,
                            step_covariance=np.eye(6) * 1e-4, confidence=confidence)
    odo._try_track = fake


def _failing_global(odo):
    from gpinet_ros.core.odometry import OdometryStep

    return lambda current, timings: OdometryStep(odo.pose, False, 'global', 'forced failure')


def _rotated(T, deg):
    return T @ make_transform(axis_angle_matrix(Z, np.radians(deg)))


def test_an_unsure_wrong_tracked_step_is_not_published(outdoor, kitti_scans):
    """Issue 26: a tracked step 16.4 deg off at confidence 0.625 was published. Now the
    second tracking (other start) disagrees, the global estimate disagrees too: the tracked
    step is refused and the scan is served by the verified global estimate instead."""
    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    for i in range(3):
        odo.update(scans[i], 0.1 * i)
    before = odo.pose.copy()
    _forced_track(odo, _rotated(ref['3_to_2'], 16.4), 0.625)
    step = odo.update(scans[3], 0.3)
    assert 'unsure' in step.message and 'without a second opinion' in step.message, step.message
    assert step.second_opinion == ''
    if step.accepted:                       # served by the global step, which is right
        assert step.path == 'recovered'
        re, te = pose_errors(invert(before) @ step.pose, ref['3_to_2'])
        assert re < 0.5 and te < 0.15, (re, te)


def test_an_unsure_wrong_tracked_step_without_a_global_pose_fails_the_scan(
        outdoor, kitti_scans):
    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    for i in range(3):
        odo.update(scans[i], 0.1 * i)
    before = odo.pose.copy()
    _forced_track(odo, _rotated(ref['3_to_2'], 16.4), 0.625)
    real_global = odo._try_global
    odo._try_global = _failing_global(odo)
    step = odo.update(scans[3], 0.3)
    assert not step.accepted and step.path == 'failed', step.message
    assert 'second tracking lands' in step.message and 'global step did not verify' in \
        step.message
    assert np.allclose(odo.pose, before)
    odo._try_global = real_global
    nxt = odo.update(scans[4], 0.4)         # the next scan recovers against scan 2
    assert nxt.accepted and nxt.path == 'recovered', nxt.message
    re, te = pose_errors(invert(before) @ nxt.pose, ref['3_to_2'] @ ref['4_to_3'])
    assert re < 0.5 and te < 0.15, (re, te)


def test_an_unsure_right_tracked_step_is_confirmed_by_a_second_tracking(
        outdoor, kitti_scans):
    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    for i in range(3):
        odo.update(scans[i], 0.1 * i)
    from gpinet_ros.core.features import prepare_cloud

    current = prepare_cloud(scans[3], outdoor.config)
    right = odo._try_track(current, odo._predict(0.1), 0.1, {}).transform
    _forced_track(odo, right, 0.625)
    step = odo.update(scans[3], 0.3)
    assert step.accepted and step.path == 'track' and step.second_opinion == 'tracking', \
        step.message
    re, te = pose_errors(step.transform, ref['3_to_2'])
    assert re < 0.5 and te < 0.15, (re, te)


def test_start_is_tracked_from_the_identity_when_the_global_step_fails(outdoor, kitti_scans):
    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    odo._try_global = _failing_global(odo)
    odo.update(scans[0], 0.0)
    step = odo.update(scans[1], 0.1)        # no global pose, no motion yet: the identity prior
    assert step.accepted and step.path == 'track', step.message
    assert 'from the prior' in step.message and 'start or reset' in step.message
    re, te = pose_errors(step.pose, ref['1_to_0'])
    assert re < 0.5 and te < 0.15, (re, te)


def test_stamp_gaps_are_relative_to_the_sensor_spacing(outdoor, kitti_scans):
    """A 2 Hz sensor's 0.5 s spacing is its rate, not a gap; a pause of 2.5 spacings is."""
    scans, _ = kitti_scans
    odo = OdometryEstimator(outdoor)
    paths = [odo.update(s, 0.5 * i).path for i, s in enumerate(scans[:4])]
    # scan 2: the first motion was measured over the first spacing, so it is the period
    # (odometry.scan_period, 0.1 s, is only the guess before any spacing is known)
    assert paths == ['origin', 'global', 'track', 'track'], paths
    assert odo._why_global(0.5) == '' and 'stamp gap' in odo._why_global(1.3)
    # a pause of more than 2.5 first spacings is a gap from the second scan on
    odo = OdometryEstimator(outdoor)
    odo.update(scans[0], 0.0)
    odo.update(scans[1], 0.1)
    assert 'stamp gap' in odo._why_global(0.3) and odo._why_global(0.2) == ''


def test_an_unsure_wrong_global_pose_is_not_published(outdoor, kitti_scans):
    """At the start, a verified but unsure global pose 20 deg off: tracking from the
    identity prior disagrees, so it is refused, and the scan is served by that tracking."""
    from gpinet_ros.core.odometry import OdometryStep

    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    wrong = _rotated(ref['1_to_0'], 20.0)
    odo._try_global = lambda current, timings: OdometryStep(
        odo.pose, True, 'global', 'forced', transform=wrong, confidence=0.6,
        step_covariance=np.eye(6) * 1e-4)
    odo.update(scans[0], 0.0)
    step = odo.update(scans[1], 0.1)
    assert 'unsure global pose' in step.message, step.message
    assert step.accepted and step.path == 'track', step.message
    re, te = pose_errors(step.pose, ref['1_to_0'])
    assert re < 0.5 and te < 0.15, (re, te)


def test_after_a_failed_scan_an_unsure_global_pose_has_no_second_opinion(
        outdoor, kitti_scans, rng):
    """The prior is stale after a failure: it cannot confirm an unsure global pose (right or
    wrong), so that pose is refused; tracking from the prior, verified, serves the scan."""
    from gpinet_ros.core.odometry import OdometryStep

    scans, ref = kitti_scans
    odo = OdometryEstimator(outdoor)
    odo.update(scans[0], 0.0)
    odo.update(scans[1], 0.1)
    assert not odo.update(rng.uniform(-30, 30, (20000, 3)), 0.2).accepted
    odo._try_global = lambda current, timings: OdometryStep(
        odo.pose, True, 'global', 'forced', transform=ref['2_to_1'], confidence=0.6,
        step_covariance=np.eye(6) * 1e-4)
    step = odo.update(scans[2], 0.3)
    assert 'prior is stale' in step.message, step.message
    assert step.accepted and step.path == 'recovered' and 'tracking' in step.message
