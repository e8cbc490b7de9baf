"""SE(3) helpers, one home each: Kabsch, transforms, pose errors, inlier labels, rotation samplers.

Transforms are named by frames, ``T_target_source``: a (4, 4) that maps source points into the
target frame (small_gicp's convention). numpy versions take (4, 4) / (K, 6); the torch versions
(suffix ``_torch``) take batches (..., 4, 4) / (..., K, 6). Correspondences are rows
[source xyz | target xyz]. Nothing here draws rotations in torch, so there is no torch sampler.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def kabsch(src: Tensor, tgt: Tensor, weights: Tensor | None = None) -> Tensor:
    """Weighted least-squares rigid fit of src onto tgt: (B, N, 3) x2, (B, N) -> (B, 4, 4).

    Reflections are fixed (det R = +1). The 3x3 SVD runs in float64: it is cheap and keeps
    near-degenerate sets from flipping an axis.
    """
    B, N, _ = src.shape
    if weights is None:
        weights = torch.ones(B, N, dtype=src.dtype, device=src.device)
    w = weights.to(torch.float64)
    w = w / w.sum(dim=1, keepdim=True).clamp_min(1e-12)                # (B, N)
    s, t = src.to(torch.float64), tgt.to(torch.float64)
    mu_s = (w.unsqueeze(-1) * s).sum(dim=1, keepdim=True)              # (B, 1, 3)
    mu_t = (w.unsqueeze(-1) * t).sum(dim=1, keepdim=True)
    H = (s - mu_s).transpose(1, 2) @ (w.unsqueeze(-1) * (t - mu_t))   # (B, 3, 3)
    U, _, Vh = torch.linalg.svd(H)
    V = Vh.transpose(1, 2)
    d = torch.sign(torch.linalg.det(V @ U.transpose(1, 2)))
    d = torch.where(d == 0, torch.ones_like(d), d)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=1))
    R = V @ D @ U.transpose(1, 2)
    T = torch.eye(4, dtype=torch.float64, device=src.device).repeat(B, 1, 1)
    T[:, :3, :3] = R
    T[:, :3, 3] = (mu_t - mu_s @ R.transpose(1, 2)).squeeze(1)
    return T.to(src.dtype)


def apply_transform(T: Tensor, points: Tensor) -> Tensor:
    """(..., 4, 4) applied to (..., N, 3) -> (..., N, 3); leading dims broadcast."""
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(4, 4) applied to (N, 3) numpy points."""
    # A contiguous rotation keeps numpy on its fast path (10x on (N, 3) @ (3, 3)).
    return points @ np.ascontiguousarray(T[:3, :3].T) + T[:3, 3]


def invert(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


# --- pose errors (the paper's RE and TE) -------------------------------------------------------

def rotation_error_deg(R: np.ndarray, R_gt: np.ndarray) -> float:
    """Geodesic angle between (3, 3) rotations in degrees (paper's RE); the cosine is clipped
    to [-1, 1]."""
    cos = (np.trace(np.asarray(R).T @ np.asarray(R_gt)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def translation_error(t: np.ndarray, t_gt: np.ndarray) -> float:
    """Euclidean distance between (3,) translations, metres (paper's TE)."""
    return float(np.linalg.norm(np.asarray(t, float) - np.asarray(t_gt, float)))


def pose_errors(T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    """(RE degrees, TE metres) of a (4, 4) estimate against a reference; (inf, inf) when the
    estimate has a non-finite entry, so it can never count as a success."""
    T, T_gt = np.asarray(T, float), np.asarray(T_gt, float)
    if not np.all(np.isfinite(T)):
        return float('inf'), float('inf')
    return rotation_error_deg(T[:3, :3], T_gt[:3, :3]), translation_error(T[:3, 3], T_gt[:3, 3])


def pose_errors_many(Ts: np.ndarray, T_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """pose_errors of (H, 4, 4) estimates against one reference, vectorised: two (H,) arrays,
    inf where an estimate has a non-finite entry."""
    Ts, T_gt = np.asarray(Ts, float), np.asarray(T_gt, float)
    cos = (np.einsum('hij,ij->h', Ts[:, :3, :3], T_gt[:3, :3]) - 1.0) / 2.0  # trace(R^T R_gt)
    with np.errstate(invalid='ignore'):
        re = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    te = np.linalg.norm(Ts[:, :3, 3] - T_gt[:3, 3], axis=1)
    bad = ~np.isfinite(Ts).reshape(len(Ts), -1).all(axis=1)
    return np.where(bad, np.inf, re), np.where(bad, np.inf, te)


def rotation_error_deg_torch(R: Tensor, R_gt: Tensor) -> Tensor:
    """Geodesic angle in degrees between (..., 3, 3) rotations: (...,)."""
    R_rel = R.transpose(-1, -2) @ R_gt
    cos = ((R_rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.rad2deg(torch.arccos(cos))


def pose_errors_torch(T: Tensor, T_gt: Tensor) -> tuple[Tensor, Tensor]:
    """(RE degrees, TE metres) of (..., 4, 4) estimates: two (...,) tensors; inf where an
    estimate has a non-finite entry."""
    re = rotation_error_deg_torch(T[..., :3, :3], T_gt[..., :3, :3])
    te = (T[..., :3, 3] - T_gt[..., :3, 3]).norm(dim=-1)
    bad = ~torch.isfinite(T).flatten(-2).all(-1)
    inf = torch.full_like(re, float('inf'))
    return torch.where(bad, inf, re), torch.where(bad, inf, te)


# --- inlier labels -----------------------------------------------------------------------------

def correspondence_residuals(corr: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(K,) distances |T p_src - p_tgt| for (K, 6) correspondences, in float64."""
    corr = np.asarray(corr, dtype=np.float64)
    return np.linalg.norm(transform_points(np.asarray(T, np.float64), corr[:, :3])
                          - corr[:, 3:6], axis=1)


def inlier_labels(corr: np.ndarray, T: np.ndarray, threshold: float) -> np.ndarray:
    """(K,) bool: residual under T strictly below `threshold` (ground truth when T = T_gt);
    all False for a non-finite T."""
    if not np.all(np.isfinite(T)):
        return np.zeros(len(corr), dtype=bool)
    return correspondence_residuals(corr, T) < threshold


def inlier_labels_torch(corr: Tensor, T: Tensor, threshold: float) -> Tensor:
    """y = 1[|T p_src - p_tgt| < threshold]: (..., N, 6), (..., 4, 4) -> (..., N) in corr's
    dtype (the training target)."""
    residual = (apply_transform(T, corr[..., :3]) - corr[..., 3:6]).norm(dim=-1)
    return (residual < threshold).to(corr.dtype)


# --- rotation samplers -------------------------------------------------------------------------

def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation about a unit axis by `angle` radians."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis * angle (radians) of a (3, 3) rotation, the log map; inverse of axis_angle_matrix."""
    R = np.asarray(R, np.float64)
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return 0.5 * axis
    return axis / (2.0 * np.sin(angle)) * angle


def rotation_about_random_axis(rng: np.random.Generator, max_angle_deg: float = 180.0,
                               axis: np.ndarray | None = None) -> np.ndarray:
    """Angle uniform in [-max, max] degrees about a uniformly random axis (or `axis`). Not
    uniform on SO(3) at 180: small angles are over-represented; see uniform_rotation."""
    if axis is None:
        axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(-max_angle_deg, max_angle_deg))
    return axis_angle_matrix(axis, angle)


def uniform_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform (Haar) on SO(3): a normalised Gaussian quaternion."""
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def make_transform(R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T
