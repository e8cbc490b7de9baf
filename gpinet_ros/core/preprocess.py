"""Cleaning and downsampling: drop NaN/Inf, crop by range, voxel grid."""

from __future__ import annotations

import numpy as np

from .config import PreprocessConfig


def finite_points(points: np.ndarray) -> np.ndarray:
    """Rows of an (N, >=3) array whose x, y, z are all finite, as (M, 3) float64."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f'expected an N x 3 point array, got shape {points.shape}')
    xyz = points[:, :3].astype(np.float64, copy=False)
    return xyz[np.isfinite(xyz).all(axis=1)]


def crop_range(xyz: np.ndarray, min_range: float, max_range: float) -> np.ndarray:
    """Keep points with min_range <= |p| <= max_range (a bound of 0 is no bound)."""
    if min_range <= 0 and max_range <= 0:
        return xyz
    r = np.linalg.norm(xyz, axis=1)
    keep = r >= min_range
    if max_range > 0:
        keep &= r <= max_range
    return xyz[keep]


def voxel_downsample(xyz: np.ndarray, voxel_size: float) -> np.ndarray:
    """Open3D voxel grid (centroid per occupied voxel)."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    return np.asarray(pcd.voxel_down_sample(voxel_size).points)


def preprocess(points: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """Clean, crop and downsample; ValueError when too little is left to register."""
    if len(points) > config.max_points:
        raise ValueError(f'cloud has {len(points)} points, more than preprocess.max_points = '
                         f'{config.max_points}; refusing it')
    xyz = crop_range(finite_points(points), config.min_range, config.max_range)
    if len(xyz) < config.min_points:
        raise ValueError(f'only {len(xyz)} finite points within range '
                         f'(preprocess.min_points = {config.min_points})')
    xyz = voxel_downsample(xyz, config.voxel_size)
    if len(xyz) < config.min_points:
        raise ValueError(f'only {len(xyz)} points left after {config.voxel_size} m voxels '
                         f'(preprocess.min_points = {config.min_points})')
    return xyz
