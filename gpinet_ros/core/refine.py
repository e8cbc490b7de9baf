"""Local refinement of a global estimate with small_gicp (GICP, VGICP, point-to-plane, ICP)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import RefineConfig
from .geometry import pose_errors

_TYPES = {'gicp': 'GICP', 'plane_icp': 'PLANE_ICP', 'icp': 'ICP'}   # KD-tree based


def worker_threads(num_threads: int) -> int:
    """refine.num_threads as small_gicp wants it: 0 = every core this process may use."""
    if num_threads > 0:
        return num_threads
    return len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()


@dataclass(eq=False)
class ICPCloud:
    """A downsampled cloud as small_gicp wants it, built once per scan by
    features.prepare_cloud and shared by ICP and verification."""

    cloud: Any                  # small_gicp.PointCloud with normals + covariances
    tree: Any                   # small_gicp.KdTree over `cloud`
    num_threads: int            # threads of its searches (refine.num_threads, 0 resolved)
    voxel_maps: dict = field(default_factory=dict)  # resolution -> GaussianVoxelMap (VGICP)

    def voxel_map(self, resolution: float):
        """VGICP target map, built on first use and kept with the cloud (a scan is the target
        of the next odometry step and of every pair it is latched for)."""
        import small_gicp

        if resolution not in self.voxel_maps:
            voxels = small_gicp.GaussianVoxelMap(resolution)
            voxels.insert(self.cloud)
            self.voxel_maps[resolution] = voxels
        return self.voxel_maps[resolution]


def icp_cloud(xyz: np.ndarray, num_neighbors: int, num_threads: int) -> ICPCloud:
    """The ICPCloud (normals + covariances, KD-tree) of an already downsampled cloud;
    num_threads: refine.num_threads (0 = all cores)."""
    import small_gicp

    num_threads = worker_threads(num_threads)

    cloud = small_gicp.PointCloud(np.ascontiguousarray(xyz, dtype=np.float64))
    tree = small_gicp.KdTree(cloud, num_threads=num_threads)
    small_gicp.estimate_normals_covariances(cloud, tree, num_neighbors=num_neighbors,
                                            num_threads=num_threads)
    return ICPCloud(cloud, tree, num_threads)


def icp_align(src_cloud: ICPCloud, tgt_cloud: ICPCloud, T_init: np.ndarray,
              config: RefineConfig) -> np.ndarray | None:
    """ICP's T_target_source from T_init, however far it moved; None when ICP does not
    converge (a non-finite pose or fewer than 10 inlier pairs)."""
    import small_gicp

    common = dict(init_T_target_source=np.asarray(T_init, dtype=np.float64),
                  max_correspondence_distance=config.max_correspondence_distance,
                  num_threads=worker_threads(config.num_threads),
                  max_iterations=config.max_iterations)
    if config.icp == 'vgicp':
        result = small_gicp.align(tgt_cloud.voxel_map(config.voxel_resolution),
                                  src_cloud.cloud, **common)
    else:
        result = small_gicp.align(tgt_cloud.cloud, src_cloud.cloud, tgt_cloud.tree,
                                  registration_type=_TYPES[config.icp], **common)
    T = np.asarray(result.T_target_source)
    if not np.isfinite(T).all() or result.num_inliers < 10:
        return None
    return T


def beyond_correction(T: np.ndarray, T_init: np.ndarray, config: RefineConfig) -> bool:
    """Whether ICP moved T_init further than max_correction_deg / max_correction_m."""
    d_rot, d_trans = pose_errors(T, T_init)
    return d_rot > config.max_correction_deg or d_trans > config.max_correction_m


def icp_refine(src_cloud: ICPCloud, tgt_cloud: ICPCloud, T_init: np.ndarray,
               config: RefineConfig) -> tuple[np.ndarray, bool]:
    """Refine T_init, an initial T_target_source, on ICPClouds: (T, accepted).

    The correction is rejected (T_init returned, accepted False) when ICP does not converge
    or moves the estimate further than max_correction_*: then ICP has slid along a degenerate
    direction rather than fixed a small error (the pipeline lets verification judge such a
    far pose when the estimate itself does not verify, Registrator._judge).
    """
    T = icp_align(src_cloud, tgt_cloud, T_init, config)
    if T is None or beyond_correction(T, T_init, config):
        return T_init, False
    return T, True


def icp_within_correction(src_cloud: ICPCloud, tgt_cloud: ICPCloud, T_init: np.ndarray,
                          config: RefineConfig) -> tuple[np.ndarray, str, np.ndarray | None]:
    """(pose, note, far): ICP's pose when it stays within max_correction_*, else T_init
    itself with ICP's pose as `far` (None when ICP stayed within them or did not converge);
    note 'icp', 'icp rejected' or 'no icp' (config.icp 'none')."""
    if config.icp == 'none':
        return T_init, 'no icp', None
    T = icp_align(src_cloud, tgt_cloud, T_init, config)
    if T is None:
        return T_init, 'icp rejected', None
    if beyond_correction(T, T_init, config):
        return T_init, 'icp rejected', T
    return T, 'icp', None
