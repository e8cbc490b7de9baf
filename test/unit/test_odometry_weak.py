"""core/weak_motion.py and odometry's degenerate steps: the prior holds the free motions."""

import numpy as np
import pytest

from gpinet_ros.core.geometry import axis_angle_matrix, make_transform, pose_errors
from gpinet_ros.core.weak_motion import held_covariance, hold_prior, weak_twists

X = np.array([1.0, 0.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])
W, H = 2.5, 2.5                 # half width, ceiling height above the sensor (m)


def _corridor(rng, at: float, box: bool, n: int = 6000) -> np.ndarray:
    """Surface samples of a bare corridor along x (walls y = +-1.2 m, floor, ceiling) seen
    from x = `at`, in the sensor frame, returns thinning out with the distance along the axis
    (no hard range cut, which ICP would lock onto), with (`box`) a 1 m box on the floor at
    x = 0: what pins the start down (a door, a sign) before it is out of view."""
    x = at + np.clip(rng.laplace(0.0, 1.5, n), -8.0, 8.0)
    side = rng.integers(0, 4, n)
    u = rng.uniform(-1.0, 1.0, n)
    y = np.where(side < 2, np.where(side == 0, -W, W), W * u)
    z = np.where(side >= 2, np.where(side == 2, -1.5, H), np.where(u > 0, H * u, 1.5 * u))
    pts = np.c_[x, y, z]
    if box:
        b = rng.uniform(-0.5, 0.5, (3000, 3))
        b[np.arange(3000), rng.integers(0, 3, 3000)] = rng.choice([-0.5, 0.5], 3000)
        pts = np.vstack([pts, b + [0.0, 0.0, -1.0]])
    return pts - [at, 0.0, 0.0] + rng.normal(0, 0.005, pts.shape)


def test_hold_prior_keeps_icp_on_the_constrained_motions_and_the_prior_on_the_held():
    prior = make_transform(axis_angle_matrix(Z, np.radians(2.0)), np.array([0.5, 0.0, 0.0]))
    icp = prior @ make_transform(axis_angle_matrix(Z, np.radians(0.5)),
                                 np.array([1.3, 0.05, 0.0]))   # slid 1.3 m along x
    pts = np.random.default_rng(0).uniform(-5, 5, (500, 3))
    held = hold_prior(icp, prior, [np.r_[0.0, 0.0, 0.0, X]], pts)
    d = np.linalg.inv(prior) @ held
    assert abs(d[0, 3]) < 1e-9                               # the prior's x
    assert d[1, 3] == pytest.approx(0.05, abs=1e-3)          # ICP's y and yaw
    assert pose_errors(d, make_transform(axis_angle_matrix(Z, np.radians(0.5))))[0] < 0.01


def test_held_covariance_states_the_prior_variance_along_the_held_motion():
    # small_gicp order (rx ry rz tx ty tz); x translation unconstrained, y coupled to it
    H = np.diag([1e4, 1e4, 1e4, 1e-9, 1e4, 1e4])
    H[3, 4] = H[4, 3] = 1e-5
    pts = np.random.default_rng(0).uniform(-5, 5, (500, 3))
    cov = held_covariance(H, error=47.0, num_inliers=100, twists=[np.r_[0.0, 0.0, 0.0, X]],
                          points=pts, sigma=0.7)          # sigma_r^2 = 2 * 47 / 94 = 1
    assert cov[0, 0] == pytest.approx(0.49)               # x (ROS order): the stated sigma
    assert cov[1, 1] == pytest.approx(1e-4, rel=1e-3)     # y: ICP's, the free x held fixed
    assert np.allclose(cov[0, 1:], 0.0, atol=1e-9)
    assert np.allclose(np.diag(cov)[3:], 1e-4, rtol=1e-3)


def test_a_bare_corridor_is_weak_along_its_axis_only():
    from gpinet_ros.core.config import profile_config
    from gpinet_ros.core.features import prepare_cloud

    rng = np.random.default_rng(1)
    cfg = profile_config('outdoor')
    a, b = (prepare_cloud(_corridor(rng, 3.0, False), cfg) for _ in range(2))
    weak = weak_twists(a, b, np.eye(4), cfg.acceptance.min_constraint)
    translations = [w for what, w in weak if 'translation' in what]
    assert translations and all(abs(w[3]) > 0.99 for w in translations), weak


def test_icp_hessian_adds_every_weak_direction_of_its_blocks():
    """A wall leaves two translations free; the clouds' weakest-motion test names one, the
    Hessian's spectrum both."""
    from types import SimpleNamespace

    rng = np.random.default_rng(3)
    pts = rng.uniform(-5, 5, (800, 3))
    cloud = SimpleNamespace(points=pts, normals=rng.normal(size=(800, 3)))   # no weak motion
    H = np.diag([1.0, 1.0, 1.0, 1e-6, 1e-6, 1.0])          # rx ry rz tx ty tz
    assert weak_twists(cloud, cloud, np.eye(4), 0.05) == []
    weak = weak_twists(cloud, cloud, np.eye(4), 0.05, H)
    assert [w for w, _ in weak] == ['ICP translation', 'ICP translation']
    span = np.abs(np.stack([t for _, t in weak]))
    assert np.allclose(span[:, [0, 1, 2, 5]], 0.0) and np.allclose(span.sum(0)[3:5], 1.0, atol=0.5)


@pytest.mark.parametrize('hold', [True, False])
def test_odometry_down_a_bare_corridor_holds_the_prior_along_its_axis(hold):
    """A sensor walked 0.5 m per scan down a corridor whose only landmark (a box) is out of
    view from scan 4 on: the bare scans are refused as degenerate, unless the constant-velocity
    prior holds the axis, when they are published with the prior's step along it and a large
    variance there (and what the walls pin down from ICP)."""
    from gpinet_ros.core.config import profile_config, with_overrides
    from gpinet_ros.core.odometry import OdometryEstimator
    from gpinet_ros.core.pipeline import Registrator

    rng = np.random.default_rng(2)
    cfg = with_overrides(profile_config('outdoor'), {'odometry.hold_weak_motions': hold,
                                                     'preprocess.min_range': 0.0})
    odo = OdometryEstimator(Registrator(cfg))
    steps = [odo.update(_corridor(rng, 0.5 * k, k < 4), 0.1 * k) for k in range(10)]
    first = next(k for k, s in enumerate(steps) if s.held or not s.accepted)
    assert first >= 4, [s.message for s in steps]            # the box pinned the start down
    bare = steps[first:]
    if not hold:
        assert not any(s.accepted for s in bare)
        assert all('degenerate' in s.message for s in bare), bare[0].message
        return
    assert all(s.accepted and s.held for s in bare), [s.message for s in bare]
    assert all('translation' in ' '.join(s.held) for s in bare)
    assert 'constant-velocity prior holds' in bare[0].message
    for s in bare:
        assert s.transform[0, 3] == pytest.approx(0.5, abs=0.05)   # the prior's walk
        assert abs(s.transform[1, 3]) < 0.05 and abs(s.transform[2, 3]) < 0.05
        assert s.step_covariance[0, 0] >= 0.5 ** 2 - 1e-9          # the axis: the prior's
        assert s.step_covariance[1, 1] < 0.01                      # the walls: ICP's
    assert steps[-1].pose[0, 3] == pytest.approx(0.5 * 9, abs=0.3)


def test_a_scan_too_sparse_at_the_voxel_is_prepared_at_a_finer_one():
    """A wall 1 m ahead (a hand-held sensor facing a corridor's end) gives 9-16 voxels at 0.5 m:
    odometry prepares it at the largest finer voxel that keeps preprocess.min_points; a scan
    without the points still fails, with the reason."""
    from gpinet_ros.core.config import profile_config, with_overrides
    from gpinet_ros.core.features import prepare_cloud
    from gpinet_ros.core.odometry import OdometryEstimator
    from gpinet_ros.core.pipeline import Registrator

    cfg = with_overrides(profile_config('outdoor'), {'preprocess.min_range': 0.0})
    rng = np.random.default_rng(4)
    wall = np.c_[np.full(5000, 1.0), rng.uniform(-0.7, 0.7, (5000, 2))]
    with pytest.raises(ValueError, match='points left after 0.5 m voxels'):
        prepare_cloud(wall, cfg)
    odo = OdometryEstimator(Registrator(cfg))
    cloud = odo._prepare(wall)
    assert cfg.preprocess.min_points <= len(cloud.points) < 400    # 0.125 m, not finer
    with pytest.raises(ValueError, match='finite points within range'):
        odo._prepare(wall[:50])
