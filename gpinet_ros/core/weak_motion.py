"""A tracked step whose geometry leaves some motions free: solve the others, predict those.

A scan that shows a corridor pins down every motion but the walk along its axis; one that shows
a wall and a little floor pins down fewer. ICP then lands anywhere along the free motions, and
verification calls the pose degenerate (core/degeneracy.py: the constraint score is low and ICP
restarted off along the weak motions does not come back). Pair mode must refuse such a pose:
nothing else says where along the free motion it is. Odometry has the constant-velocity prior,
which does (up to how much the motion changed in one scan period). Degeneracy-aware estimation
(Zhang, Kaess and Singh, "On degeneracy of optimization-based state estimation problems",
ICRA 2016) keeps the measurement along the constrained directions and the prior along the
degenerate ones; this module does that for one step:

- weak_twists: the motions that core.degeneracy.weak_motions calls weak (ratio under
  acceptance.min_constraint) in either cloud, as twists of the step (small_gicp order rx ry
  rz tx ty tz, right perturbation, the current scan's frame);
- hold_prior: the ICP step with its component along those twists replaced by the prior's, in
  a metric where a rotation counts as the arc it sweeps at the scan's RMS range (so that
  metres and radians compare);
- held_covariance: ICP's covariance on the constrained motions (the held ones fixed) and a
  stated variance along the held ones (prior_sigma: the prior is no better than the step it
  extrapolates, nor than ICP's reach).
"""

from __future__ import annotations

import numpy as np

from .degeneracy import weak_motions
from .geometry import axis_angle_matrix, invert, make_transform, rotation_vector, transform_points


def _metric(points: np.ndarray) -> np.ndarray:
    """diag(L, L, L, 1, 1, 1): a rotation of theta moves points by ~theta L, L the RMS range."""
    L = max(float(np.sqrt(np.mean(np.einsum('ij,ij->i', points, points)))), 1e-6)
    return np.diag([L, L, L, 1.0, 1.0, 1.0])


def weak_twists(src, tgt, T: np.ndarray, min_ratio: float,
                H: np.ndarray | None = None) -> list[tuple[str, np.ndarray]]:
    """[(what, unit twist)] of the step T = T_prev_curr along which src (the current scan) or
    tgt (the previous one) is weak: a translation d is the twist (0, d), a rotation about an
    axis a through c is (a, c x a); the target's are carried into the current frame by T.
    weak_motions gives the weakest motion of each block only (what verification's slide
    test tries), and a wall leaves two translations free: with H (ICP's Hessian, small_gicp
    order, against whatever it tracked on) every eigenvector of its translation and rotation
    blocks under min_ratio of the block's largest eigenvalue is weak too ('ICP ...'), since
    ICP did not pin it down either."""
    out = []
    for side, cloud in (('source', src), ('target', tgt)):
        for kind, ratio, v in weak_motions(cloud.points, cloud.normals):
            if ratio >= min_ratio:
                continue
            if kind == 'translation':
                d = v if side == 'source' else T[:3, :3].T @ v
                twist = np.r_[0.0, 0.0, 0.0, d]
            else:
                centre = cloud.points.mean(axis=0)
                a = v if side == 'source' else T[:3, :3].T @ v
                c = centre if side == 'source' else transform_points(invert(T), centre[None])[0]
                twist = np.r_[a, np.cross(c, a)]
            out.append((f'{side} {kind}', twist / np.linalg.norm(twist)))
    if H is not None:
        H = np.asarray(H, np.float64)
        for kind, block, rows in (('rotation', H[:3, :3], slice(0, 3)),
                                  ('translation', H[3:, 3:], slice(3, 6))):
            eig, vec = np.linalg.eigh(0.5 * (block + block.T))
            for e, v in zip(eig, vec.T):
                if e < min_ratio * max(eig[-1], 1e-12):
                    twist = np.zeros(6)
                    twist[rows] = v
                    out.append((f'ICP {kind}', twist))
    return out


def _basis(twists: list[np.ndarray], D: np.ndarray) -> np.ndarray:
    """Orthonormal columns (metric D) spanning the held twists. Both clouds are usually weak
    the same way: twists within ~30 deg of each other are one motion (two unit vectors at
    angle a have singular values sqrt(1 +- cos a), a ratio of 0.25 at 28 deg), so that their
    small difference is not held as a motion of its own."""
    W = np.stack([D @ w for w in twists], axis=1)
    W /= np.linalg.norm(W, axis=0)
    U, s, _ = np.linalg.svd(W, full_matrices=False)
    return U[:, s > 0.25 * s.max()]


def _twist(T: np.ndarray) -> np.ndarray:
    """First-order twist (rx ry rz tx ty tz) of a small motion."""
    return np.r_[rotation_vector(T[:3, :3]), T[:3, 3]]


def _exp(xi: np.ndarray) -> np.ndarray:
    w = xi[:3]
    angle = float(np.linalg.norm(w))
    R = axis_angle_matrix(w / angle, angle) if angle > 1e-12 else np.eye(3)
    return make_transform(R, xi[3:])


def hold_prior(T_icp: np.ndarray, prior: np.ndarray, twists: list[np.ndarray],
               points: np.ndarray) -> np.ndarray:
    """T_prev_curr: ICP's step along the constrained motions, the prior's along `twists`."""
    D = _metric(points)
    B = _basis(twists, D)
    delta = D @ _twist(invert(prior) @ T_icp)         # ICP's correction of the prior
    kept = np.linalg.solve(D, delta - B @ (B.T @ delta))
    return prior @ _exp(kept)


def prior_sigma(prior: np.ndarray, points: np.ndarray, reach: float) -> float:
    """How far (m, rotations as arcs at the RMS range) a held motion may be off: the prior is
    no better than the whole step it extrapolates (the motion may have stopped), nor than
    ICP's reach (refine.max_correspondence_distance)."""
    return max(reach, float(np.linalg.norm(_metric(points) @ _twist(prior))))


def held_covariance(H: np.ndarray, error: float, num_inliers: int,
                    twists: list[np.ndarray], points: np.ndarray, sigma: float) -> np.ndarray:
    """(6, 6) covariance, x y z rx ry rz (as odometry.icp_covariance): on the constrained
    motions sigma_r^2 (Q^T H Q)^-1, ICP's Gauss-Newton covariance with the held motions fixed
    (Q: the complement of the held twists; sigma_r^2 from the residuals), and sigma^2 (m,
    rotations as arcs at the RMS range) along each held motion. H: ICP's Hessian in
    small_gicp order (rx ry rz tx ty tz)."""
    D = _metric(points)
    B = _basis(twists, D)
    U = np.linalg.svd(B, full_matrices=True)[0]
    Q = U[:, B.shape[1]:]                           # the constrained motions, metric D
    Dinv = np.linalg.inv(D)
    Hn = Dinv @ np.asarray(H, np.float64) @ Dinv
    sigma_r2 = 2.0 * max(error, 0.0) / max(num_inliers - 6, 1)
    cov = sigma_r2 * Q @ np.linalg.pinv(Q.T @ Hn @ Q) @ Q.T + sigma ** 2 * (B @ B.T)
    cov = Dinv @ cov @ Dinv
    order = [3, 4, 5, 0, 1, 2]                      # small_gicp order -> (x y z rx ry rz)
    cov = cov[np.ix_(order, order)]
    return 0.5 * (cov + cov.T)
