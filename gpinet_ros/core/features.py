"""Front end: downsampled cloud, normals, FPFH descriptors for a keypoint budget, and the
sensor's view of the cloud (its sensor model, measured on the raw points, and range images)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .config import GPINetConfig
from .degeneracy import constraint_score
from .preprocess import cleaned_and_downsampled
from .refine import ICPCloud, icp_cloud
from .sensor import measure_sensor, SensorModel


@dataclass(frozen=True)
class CloudFeatures:
    """One cloud ready to be matched; reusable when the cloud is the next pair's target."""

    points: np.ndarray      # (M, 3) float64 downsampled cloud
    normals: np.ndarray     # (M, 3) float64, oriented towards the sensor origin
    keypoints: np.ndarray   # (K,) int64 rows of `points` that carry a descriptor
    fpfh: np.ndarray        # (K, 33) float32, L2-normalised rows
    timings_ms: dict = field(default_factory=dict)
    icp: ICPCloud | None = field(default=None, repr=False, compare=False)  # same points
    # the finite in-range input points before the voxel grid (a reference, not a copy): what
    # the sensor model and the free-space test's range image are measured on, because voxel
    # centroids lie off the rays that saw the surface (results/free_space_bins.md)
    raw: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def keypoint_xyz(self) -> np.ndarray:
        return self.points[self.keypoints]

    @property
    def described(self) -> bool:
        """FPFH computed (prepare_cloud leaves it for add_fpfh: odometry's tracking needs none)."""
        return len(self.fpfh) > 0

    @cached_property
    def constraint(self) -> float:
        """Geometric constraint score (core/degeneracy.py), computed on first use; a frozen
        dataclass still takes cached_property, which writes the instance __dict__ directly."""
        return constraint_score(self.points, self.normals)

    @cached_property
    def sensor(self) -> SensorModel:
        """The sensor model of the cloud (core/sensor.py), measured on the raw points on
        first use (10-16 ms): a cloud whose free-space test never runs does not pay for it."""
        return measure_sensor(self.points if self.raw is None else self.raw)

    @property
    def structure(self) -> np.ndarray:
        """(M,) bool: points off planes (corners, edges, objects): their 8 nearest neighbours
        stray from the point's own tangent plane by more than 15% of their distance on
        average (small_gicp's covariances are regularised to planes, so they cannot say
        this). The criterion the verification model was fitted with."""
        return self.structure_of(np.arange(len(self.points)))

    def structure_of(self, rows: np.ndarray) -> np.ndarray:
        """`structure` of some rows, each computed on first use and kept with the cloud: the
        verification samples a few thousand rows, and a tracked scan (odometry) need not pay
        for the 8-NN of all its points."""
        known = self.__dict__.get('_structure')
        if known is None:
            known = np.full(len(self.points), -1, np.int8)      # -1: not computed yet
            self.__dict__['_structure'] = known
        rows = np.asarray(rows, np.int64)
        todo = rows[known[rows] < 0]
        if len(todo):
            # np.take, not fancy indexing: a fifth of the time on these gathers
            p, n = np.take(self.points, todo, axis=0), np.take(self.normals, todo, axis=0)
            idx, sq = self.icp.tree.batch_knn_search(p, 8, num_threads=self.icp.num_threads)
            heights = np.einsum('rki,ri->rk', np.take(self.points, idx.astype(np.int64), axis=0),
                                n)                     # the neighbours' along the normal
            off_plane = np.abs(heights - np.einsum('ri,ri->r', p, n)[:, None]).sum(1)
            spread = np.sqrt(np.maximum(sq, 0.0)).sum(axis=1)
            known[todo] = off_plane > 0.15 * np.maximum(spread, 1e-12)
        return known[rows] > 0


def range_bins(p: np.ndarray, bin_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(bin index, range) of points around their frame's origin, bins of bin_deg x bin_deg
    in azimuth and elevation."""
    r = np.sqrt(np.einsum('ij,ij->i', p, p))
    az = np.degrees(np.arctan2(p[:, 1], p[:, 0])) + 180.0
    el = np.degrees(np.arcsin(np.clip(p[:, 2] / np.maximum(r, 1e-9), -1.0, 1.0))) + 90.0
    cols = int(math.ceil(360.0 / bin_deg))
    b = (np.minimum(el // bin_deg, 180.0 / bin_deg - 1) * cols
         + np.minimum(az // bin_deg, cols - 1)).astype(np.int64)
    return b, r


def range_image(points: np.ndarray, bin_deg: float) -> np.ndarray:
    """Coarse range image of a cloud around its sensor origin: the minimum range per
    bin_deg x bin_deg bin (inf where the sensor saw nothing), flattened. The sensor model of
    the free-space test (core/verification.py): a scan or depth fragment is seen from its
    frame's origin, so nothing lies between the origin and the nearest surface it saw."""
    b, r = range_bins(points, bin_deg)
    image = np.full(int(math.ceil(360.0 / bin_deg) * math.ceil(180.0 / bin_deg)), np.inf)
    np.minimum.at(image, b, r)
    return image


# same cloud, same values
_CACHED = ('constraint', '_structure', 'sensor', '_free_space')


def _share_cache(src: CloudFeatures, out: CloudFeatures) -> CloudFeatures:
    """`out`, a copy of `src` described anew, with the scores already computed for `src`."""
    for name in _CACHED:
        if name in src.__dict__:
            out.__dict__[name] = src.__dict__[name]
    return out


def sample_keypoints(num_points: int, budget: int, seed: int) -> np.ndarray:
    """Uniform random subset (sorted) of at most `budget` rows, deterministic per cloud size."""
    if num_points <= budget:
        return np.arange(num_points, dtype=np.int64)
    rng = np.random.default_rng(seed + num_points)
    return np.sort(rng.choice(num_points, size=budget, replace=False)).astype(np.int64)


def compute_features(points: np.ndarray, config: GPINetConfig) -> CloudFeatures:
    """Preprocess a raw (N, 3) cloud and describe its keypoints with FPFH."""
    return add_fpfh(prepare_cloud(points, config), config)


def prepare_cloud(points: np.ndarray, config: GPINetConfig) -> CloudFeatures:
    """The cheap stage: downsampled cloud, normals, covariances and KD-tree, no descriptors
    (what odometry's tracking needs; `add_fpfh` adds them when a global step runs)."""
    import time

    t0 = time.perf_counter()
    raw, xyz = cleaned_and_downsampled(points, config.preprocess)
    t1 = time.perf_counter()
    # small_gicp estimates normals and covariances in one multi-threaded pass; the same cloud
    # and KD-tree then serve ICP, so a scan is prepared once however often it is matched.
    icp = icp_cloud(xyz, config.features.normal_neighbors, config.refine.num_threads)
    normals = np.asarray(icp.cloud.normals())[:, :3]
    # A consistent sign makes FPFH comparable across scans; sensors look from the origin.
    flip = np.einsum('ij,ij->i', normals, xyz) > 0
    normals[flip] *= -1.0
    t2 = time.perf_counter()
    timings = {'preprocess': 1e3 * (t1 - t0), 'normals': 1e3 * (t2 - t1)}
    return CloudFeatures(xyz, normals, np.zeros(0, np.int64), np.zeros((0, 33), np.float32),
                         timings, icp, raw)


def add_fpfh(cloud: CloudFeatures, config: GPINetConfig) -> CloudFeatures:
    """The prepared cloud with FPFH for features.num_keypoints keypoints (a copy sharing its
    ICP cloud and cached scores); a cloud that already carries descriptors is returned as is."""
    import time

    if cloud.described:
        return cloud
    t0 = time.perf_counter()
    keypoints, desc = describe(cloud.points, cloud.normals, config.features.num_keypoints,
                               config)
    timings = dict(cloud.timings_ms, fpfh=1e3 * (time.perf_counter() - t0))
    return _share_cache(cloud, CloudFeatures(cloud.points, cloud.normals, keypoints, desc,
                                             timings, cloud.icp, cloud.raw))


def describe(xyz: np.ndarray, normals: np.ndarray, budget: int,
             config: GPINetConfig) -> tuple[np.ndarray, np.ndarray]:
    """(keypoint rows, L2-normalised FPFH (K, 33) float32) for a keypoint budget."""
    import open3d as o3d

    feat = config.features
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pcd.normals = o3d.utility.Vector3dVector(normals)
    keypoints = sample_keypoints(len(xyz), budget, feat.seed)
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(feat.fpfh_radius, feat.fpfh_max_nn),
        keypoints.tolist())
    desc = np.asarray(fpfh.data, dtype=np.float32).T          # (K, 33); Open3D gives (33, K)
    desc /= np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)
    return keypoints, desc


def with_keypoints(f: CloudFeatures, budget: int, config: GPINetConfig) -> CloudFeatures:
    """The same cloud (points, normals, ICP cloud shared, not copied) described at another
    keypoint budget: the escalated attempt of the pipeline."""
    import time

    t0 = time.perf_counter()
    keypoints, desc = describe(f.points, f.normals, budget, config)
    return _share_cache(f, CloudFeatures(f.points, f.normals, keypoints, desc,
                                         {'fpfh': 1e3 * (time.perf_counter() - t0)}, f.icp,
                                         f.raw))
