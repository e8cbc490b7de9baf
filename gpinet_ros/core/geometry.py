"""SE(3) helpers: weighted Kabsch (torch, batched), errors and random rotations (numpy)."""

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
    return points @ T[:3, :3].T + T[:3, 3]


def invert(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def rotation_error_deg(R: np.ndarray, R_gt: np.ndarray) -> float:
    """Geodesic angle between two rotations, degrees (paper's RE)."""
    cos = (np.trace(R.T @ R_gt) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def translation_error(t: np.ndarray, t_gt: np.ndarray) -> float:
    """Euclidean distance between translations, metres (paper's TE)."""
    return float(np.linalg.norm(np.asarray(t) - np.asarray(t_gt)))


def pose_errors(T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    """(RE degrees, TE metres) of an estimate against a reference."""
    return rotation_error_deg(T[:3, :3], T_gt[:3, :3]), translation_error(T[:3, 3], T_gt[:3, 3])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation about a unit axis by `angle` radians."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def random_rotation(rng: np.random.Generator, max_angle_deg: float = 180.0,
                    axis: np.ndarray | None = None) -> np.ndarray:
    """Rotation by a uniform angle in [-max, max] about `axis` (random unit axis if None)."""
    if axis is None:
        axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(-max_angle_deg, max_angle_deg))
    return axis_angle_matrix(axis, angle)


def make_transform(R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T
