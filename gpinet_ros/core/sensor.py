"""A sensor model measured from the cloud itself: viewpoint, angular sampling, field of view,
range noise, point spacing and range, and the metric scales that follow from them.

Everything is measured on deterministic subsamples, so one call costs milliseconds whatever
the cloud's size: the neighbour statistics (spacing, range noise, angular sampling,
occlusion) on the points of a hashed subset of cubic cells (whole cells are kept, so inside
them the spatial and angular densities, and with them nearest-neighbour distances, are the
cloud's own), ranges and the field of view on a stride subsample (the coverage on a
COVERAGE_DEG grid).

Angles are taken in the model's `frame`: the cloud's own frame when its directions surround
the origin (a spinning LiDAR: azimuth about z), else a frame whose x axis is the mean viewing
direction and whose azimuth runs along the wider spread (a camera or a solid-state LiDAR: no
pole inside the field of view, whatever axis convention the driver uses).

Viewpoint rule: an organised cloud, or one with a ring or per-point time field, is one scan.
Otherwise the origin is a plausible viewpoint when (a) points seldom lie behind one another
along rays from it (a scan has one return per ray: points whose angular neighbour within 1.5
angular steps is nearer by over 10% of the range plus 5 cm are depth edges only;
OCCLUSION_SHARE_MAX), and (b) the point spacing grows with the range (a sensor samples
angles, so its spacing is range x angular step; a cloud resampled in space, as a TSDF-fused
fragment or a map, has one spacing everywhere: SPACING_GROWTH_MIN). 3DMatch fragments pass
(a), fused from a short camera path, and fail (b). Known limit: a scan voxelised far coarser
than its own spacing everywhere loses (b) too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

COVERAGE_DEG = 2.0              # coverage grid (degrees) for "where the sensor looked"
OCCLUSION_SHARE_MAX = 0.25      # more points behind nearer ones: no single viewpoint
SPACING_GROWTH_MIN = 0.2        # spacing growing slower with range: resampled, no viewpoint
RING_FIELDS = ('ring', 'line', 'laser_id', 'channel')
TIME_FIELDS = ('t', 'time', 'timestamp', 'offset_time')
_SUBSAMPLE = 4000               # points per measurement after the cell subsample
_QUERIES = 800                 # query points per neighbour statistic


@dataclass(frozen=True)
class SensorModel:
    """What the cloud says about the sensor that took it. Angles in degrees, lengths in m."""

    has_viewpoint: bool
    why: str                    # 'organised', 'ring field', 'plausible origin: ...', 'no ...'
    points: int                 # finite points measured on
    panoramic: bool             # directions surround the origin (spinning LiDAR)
    azimuth_step_deg: float     # angular sampling along the wider axis of the field of view
    elevation_step_deg: float   # ... and across it (ring spacing of a spinning LiDAR)
    angular_step_deg: float     # median angular nearest-neighbour distance
    azimuth_fov_deg: tuple      # (lo, hi), 1st-99th percentile of azimuth in `frame`
    elevation_fov_deg: tuple
    occlusion_share: float      # share of points behind a nearer angular neighbour
    spacing_growth: float       # d log(spacing) / d log(range): ~1 a scan, ~0 resampled
    range_noise: float          # median point-to-local-plane residual
    spacing: float              # median nearest-neighbour distance
    median_range: float
    far_range: float            # 95th percentile of the range
    # rotation: angles are those of points @ frame (rows: frame axes in the cloud's frame)
    frame: np.ndarray = field(default_factory=lambda: np.eye(3), compare=False, repr=False)
    # (elevation bins, azimuth bins) bool on a COVERAGE_DEG grid over [-90, 90] x [-180, 180]
    coverage: np.ndarray = field(default_factory=lambda: np.ones((1, 1), bool), compare=False,
                                 repr=False)

    def angles(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(azimuth deg, elevation deg, range) of points (in the cloud's frame) in `frame`."""
        return _angles(np.asarray(points, np.float64) @ self.frame.T)

    def looked(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the direction of each point lies where this sensor returned points
        (its coverage grid); a free-space test belongs only there."""
        az, el, _ = self.angles(points)
        rows, cols = _coverage_index(az, el)
        return self.coverage[rows, cols]

    def summary(self) -> dict:
        """Flat numbers for logs and tables."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in ('frame', 'coverage')}
        out['coverage_share'] = float(self.coverage.mean())
        return out


@dataclass(frozen=True)
class Scales:
    """Metric scales of the pipeline that follow from one cloud scale (see scales_from)."""

    scale: float
    voxel: float
    fpfh_radius: float
    inlier_threshold: float
    overlap_radius: float


# Named multiples of the scale (= the voxel). They are today's presets' ratios (core/config.py
# profile_config): indoor voxel 0.05, FPFH 0.25 (5x), inlier 0.10 (2x), overlap 0.10 (2x);
# outdoor voxel 0.5, FPFH 2.5 (5x), inlier 0.6 (1.2x), overlap 1.0 (2x). The inlier multiple is
# the two presets' geometric mean (1.55): 0.08 indoor, 0.78 outdoor.
FPFH_MULTIPLE = 5.0
INLIER_MULTIPLE = 1.55
OVERLAP_MULTIPLE = 2.0
# The scale rule: the larger of SPACING_MULTIPLE x spacing (a voxel finer than the points only
# copies them) and the far range / RANGE_DIVISOR (as KISS-ICP derives its voxel from the
# maximum range: a scan's far points are sparse, and its features must reach them). On the
# bundled data: KITTI HDL-64 -> 0.50 m, 3DMatch fragment -> 0.045 m (studies/sensor_models).
SPACING_MULTIPLE = 3.0
RANGE_DIVISOR = 75.0


def cloud_scale(cloud) -> float:
    """The metric scale (m) of one cloud (a SensorModel or an (N, 3) array): the voxel size
    max(SPACING_MULTIPLE * spacing, far_range / RANGE_DIVISOR)."""
    model = cloud if isinstance(cloud, SensorModel) else measure_sensor(cloud)
    return float(max(SPACING_MULTIPLE * model.spacing, model.far_range / RANGE_DIVISOR))


def pair_scale(a, b) -> float:
    """One scale for a pair: the coarser cloud's (both must be downsampled alike)."""
    return max(cloud_scale(a), cloud_scale(b))


def scales_from(scale: float) -> Scales:
    """The pipeline's scales as named multiples of the cloud scale (the voxel)."""
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f'scale must be a positive finite length, got {scale!r}')
    return Scales(scale, scale, FPFH_MULTIPLE * scale, INLIER_MULTIPLE * scale,
                  OVERLAP_MULTIPLE * scale)


def measure_sensor(points: np.ndarray, fields: dict | None = None,
                   organised_shape: tuple | None = None) -> SensorModel:
    """Measure the sensor model of one cloud in its own frame.

    points: (N, >=3); non-finite rows are dropped. fields: per-point arrays by name (e.g. from
    a PointCloud2: 'ring', 't'); their presence is evidence of a single scan. organised_shape:
    (height, width) of an organised cloud (height > 1), e.g. a depth image or an Ouster scan.
    """
    xyz = np.asarray(points)
    if xyz.ndim != 2 or xyz.shape[1] < 3:
        raise ValueError(f'expected an N x 3 point array, got shape {xyz.shape}')
    stride = _finite(xyz[_stride(len(xyz), 4 * _SUBSAMPLE), :3])
    if len(stride) < 50:
        raise ValueError(f'only {len(stride)} finite points: too few to measure a sensor model')
    r_stride = np.linalg.norm(stride, axis=1)
    median_range, far_range = (float(q) for q in np.quantile(r_stride, (0.5, 0.95)))
    # One subset of whole 3D cells serves every neighbour statistic: inside a kept cell the
    # spatial and angular densities, and with them nearest-neighbour distances, are the
    # cloud's own. It is the only pass over all points.
    sub = _finite(xyz[_cell_subset(xyz, far_range / 60.0, _SUBSAMPLE), :3])
    frame, panoramic = _view_frame(stride / r_stride[:, None])
    az, el, _ = _angles(stride @ frame.T)
    coverage = np.zeros((int(180 / COVERAGE_DEG), int(360 / COVERAGE_DEG)), bool)
    coverage[_coverage_index(az, el)] = True
    spacing, noise, growth = _spacing_noise_growth(sub)
    steps = _angular_steps(sub @ frame.T)
    viewpoint, why = _viewpoint(fields, organised_shape, steps['occlusion_share'], growth)
    return SensorModel(
        has_viewpoint=viewpoint, why=why, points=len(xyz), panoramic=panoramic,
        azimuth_step_deg=steps['azimuth'], elevation_step_deg=steps['elevation'],
        angular_step_deg=steps['nearest'],
        azimuth_fov_deg=tuple(float(v) for v in np.quantile(az, (0.01, 0.99))),
        elevation_fov_deg=tuple(float(v) for v in np.quantile(el, (0.01, 0.99))),
        occlusion_share=steps['occlusion_share'], spacing_growth=growth,
        range_noise=noise, spacing=spacing,
        median_range=median_range, far_range=far_range, frame=frame, coverage=coverage)


# --- pieces -------------------------------------------------------------------------------------

def _stride(n: int, limit: int) -> np.ndarray:
    return np.arange(0, n, max(1, -(-n // limit)))


def _angles(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = np.sqrt(np.einsum('ij,ij->i', p, p))
    az = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    el = np.degrees(np.arcsin(np.clip(p[:, 2] / np.maximum(r, 1e-12), -1.0, 1.0)))
    return az, el, r


def _coverage_index(az: np.ndarray, el: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rows = np.clip(((el + 90.0) // COVERAGE_DEG).astype(np.int64), 0,
                   int(180 / COVERAGE_DEG) - 1)
    cols = np.clip(((az + 180.0) // COVERAGE_DEG).astype(np.int64), 0,
                   int(360 / COVERAGE_DEG) - 1)
    return rows, cols


def _view_frame(p: np.ndarray) -> tuple[np.ndarray, bool]:
    """Of unit directions: (rotation whose rows are the angular frame's axes, panoramic).
    Directions whose mean is short surround the origin: keep the cloud's frame. Else x = the
    mean direction, z the direction of least spread across it (azimuth runs along the wider
    field of view)."""
    unit = p
    mean = unit.mean(axis=0)
    if np.linalg.norm(mean) < 0.5:
        return np.eye(3), True
    x = mean / np.linalg.norm(mean)
    across = unit - np.outer(unit @ x, x)
    _, vectors = np.linalg.eigh(across.T @ across)
    z = vectors[:, 1]                           # smallest nonzero spread (vectors[:, 0] ~ x)
    z = z - (z @ x) * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z]), False


def _finite(p: np.ndarray) -> np.ndarray:
    p = p.astype(np.float64, copy=False)
    with np.errstate(invalid='ignore', over='ignore'):
        r2 = np.einsum('ij,ij->i', p, p)
    return p.compress(np.isfinite(r2) & (r2 > 1e-12), axis=0)


def _cell_subset(xyz: np.ndarray, cell: float, limit: int) -> np.ndarray:
    """Rows of the points in a deterministic hashed subset of cubic cells of size `cell`:
    whole cells are kept, about `limit` rows in all (non-finite rows may be among them)."""
    if len(xyz) <= limit:
        return np.arange(len(xyz))
    with np.errstate(invalid='ignore', over='ignore'):
        keys = (xyz[:, :3] * (1.0 / max(cell, 1e-6))).astype(np.int32)   # NaN: some cell
    h = keys[:, 0] * np.int32(73856093)           # int32 arithmetic wraps: still a hash
    h ^= keys[:, 1] * np.int32(19349663)
    h ^= keys[:, 2] * np.int32(83492791)
    # mix the bits, else neighbouring cells are kept together and the subset clusters
    h = h.astype(np.int64) & 0xFFFFFFFF
    h ^= h >> 16
    h = (h * 0x45D9F3B) & 0xFFFFFFFF
    h ^= h >> 16
    every = -(-len(xyz) // limit)
    while every > 1:                    # few cells (a small cloud): keep more of them
        rows = np.flatnonzero(h % every == 0)
        if len(rows) >= limit // 4:
            return rows
        every = every // 2
    return np.arange(len(xyz))


def _knn(cloud: np.ndarray, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    import small_gicp

    tree = small_gicp.KdTree(small_gicp.PointCloud(np.ascontiguousarray(cloud)), num_threads=1)
    idx, sq = tree.batch_knn_search(np.ascontiguousarray(queries), k, num_threads=1)
    return np.asarray(idx), np.sqrt(np.maximum(np.asarray(sq), 0.0))


def _spacing_noise_growth(sub: np.ndarray) -> tuple[float, float, float]:
    """(median nearest-neighbour distance, median residual to the local plane of 12
    neighbours, spacing growth). Residuals of planar neighbourhoods only: a line of one
    ring's points fixes no plane. Spacing growth: slope of log nearest-neighbour distance
    against log range between the nearest and farthest tenth of the points (a sensor samples
    angles, so its spacing grows with the range, slope ~1; a cloud resampled on a grid, a
    fused fragment or a map, has one spacing everywhere, slope ~0); nan when the ranges
    span less than a factor 1.3."""
    q = sub[_stride(len(sub), _QUERIES)]
    k = min(12, len(sub))
    idx, dist = _knn(sub, q, k)
    nn = dist[:, 1]
    spacing = float(np.median(nn))
    r = np.linalg.norm(q, axis=1)
    lo, hi = np.quantile(r, (0.1, 0.9))
    near, far = r <= lo, r >= hi
    growth = float('nan')
    if hi > 1.3 * lo and near.any() and far.any():
        d_near, d_far = np.median(nn[near]), np.median(nn[far])
        if d_near > 0 and d_far > 0:
            ratio = np.median(r[far]) / np.median(r[near])
            growth = float(np.log(d_far / d_near) / np.log(ratio))
    nb = sub[idx]                                          # (Q, k, 3)
    centred = nb - nb.mean(axis=1, keepdims=True)
    eig = np.linalg.eigvalsh(np.einsum('qki,qkj->qij', centred, centred) / k)
    planar = (eig[:, 1] > 0.15 * eig[:, 2]) & (eig[:, 0] < 0.3 * eig[:, 1])
    if planar.mean() < 0.05:            # sparse rings: neighbourhoods are lines
        return spacing, float('nan'), growth
    noise = np.sqrt(np.maximum(eig[planar, 0], 0.0) * k / max(k - 3, 1))
    return spacing, float(np.median(noise)), growth


def _angular_steps(p: np.ndarray) -> dict:
    """Angular sampling from each query's 8 angular neighbours: the azimuth step is the
    nearest neighbour roughly level with it, the elevation step the nearest roughly above
    or below (a grid's row and column pitch; a rosette gives about equal steps); plus the
    occlusion share (see the module's viewpoint rule)."""
    a, e, rr = _angles(p)
    u = p / rr[:, None]
    qrows = _stride(len(u), _QUERIES)
    k = min(9, len(u))
    idx, chord = _knn(u, u[qrows], k)
    idx, chord = idx[:, 1:], chord[:, 1:]
    ang = np.degrees(2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)))
    nearest = float(np.median(ang[:, 0]))
    d_az = (a[idx] - a[qrows, None] + 180.0) % 360.0 - 180.0
    d_h = np.abs(d_az) * np.cos(np.radians(e[qrows, None]))
    d_v = np.abs(e[idx] - e[qrows, None])
    level = np.where(d_v < 0.5 * d_h, ang, np.inf).min(axis=1)
    above = np.where(d_h < 0.5 * d_v, ang, np.inf).min(axis=1)
    azimuth = float(np.median(level[np.isfinite(level)])) if np.isfinite(level).any() else nearest
    elevation = float(np.median(above[np.isfinite(above)])) if np.isfinite(above).any() \
        else nearest
    near = ang < 1.5 * max(nearest, 1e-6)
    r_q = rr[qrows, None]
    behind = near & (rr[idx] < 0.9 * r_q - 0.05)
    return {'nearest': nearest, 'azimuth': azimuth, 'elevation': elevation,
            'occlusion_share': float(behind.any(axis=1).mean())}


def _viewpoint(fields: dict | None, organised_shape, occlusion: float,
               growth: float) -> tuple[bool, str]:
    if organised_shape is not None and len(organised_shape) == 2 and organised_shape[0] > 1:
        return True, f'organised ({organised_shape[0]} x {organised_shape[1]})'
    names = {str(n).lower() for n in (fields or {})}
    for group, label in ((RING_FIELDS, 'ring field'), (TIME_FIELDS, 'time field')):
        found = sorted(names.intersection(group))
        if found:
            return True, f'{label} ({found[0]})'
    if occlusion > OCCLUSION_SHARE_MAX:
        return False, (f'no single viewpoint: {occlusion:.1%} of points lie behind a nearer '
                       f'neighbour along rays from the origin (> {OCCLUSION_SHARE_MAX:.0%}: '
                       'several viewpoints, a map)')
    if growth < SPACING_GROWTH_MIN:         # nan (too little range spread) passes
        return False, (f'no single viewpoint: point spacing does not grow with the range '
                       f'(growth {growth:.2f} < {SPACING_GROWTH_MIN}: resampled in space, '
                       'a fused fragment or a map)')
    return True, (f'plausible origin: spacing grows with the range (growth {growth:.2f}) and '
                  f'{occlusion:.1%} of points lie behind a nearer neighbour along the rays')
