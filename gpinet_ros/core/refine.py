"""Local refinement of a global estimate with small_gicp (GICP / point-to-plane / ICP)."""

from __future__ import annotations

import numpy as np

from .config import RefineConfig
from .geometry import pose_errors

_TYPES = {'gicp': 'GICP', 'plane_icp': 'PLANE_ICP', 'icp': 'ICP'}


def icp_refine(src_xyz: np.ndarray, tgt_xyz: np.ndarray, T_init: np.ndarray,
               config: RefineConfig, voxel_size: float,
               num_threads: int = 2) -> tuple[np.ndarray, bool]:
    """Refine T_init (maps src into tgt). Returns (T, accepted).

    The correction is rejected (T_init returned, accepted False) when ICP does not converge
    or moves the estimate further than max_correction_*: then ICP has slid along a degenerate
    direction rather than fixed a small error.
    """
    import small_gicp

    result = small_gicp.align(
        np.ascontiguousarray(tgt_xyz, dtype=np.float64),
        np.ascontiguousarray(src_xyz, dtype=np.float64),
        init_T_target_source=np.asarray(T_init, dtype=np.float64),
        registration_type=_TYPES[config.icp], downsampling_resolution=voxel_size,
        max_correspondence_distance=config.max_correspondence_distance,
        num_threads=num_threads, max_iterations=config.max_iterations)
    T = np.asarray(result.T_target_source)
    if not np.isfinite(T).all() or result.num_inliers < 10:
        return T_init, False
    d_rot, d_trans = pose_errors(T, T_init)
    if d_rot > config.max_correction_deg or d_trans > config.max_correction_m:
        return T_init, False
    return T, True
