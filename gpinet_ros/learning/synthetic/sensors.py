"""Ray-cast sensor models: pinhole depth cameras (three noise models), fragments fused from
depth frames along a short camera path and resampled in space (3DMatch-like), spinning LiDARs
(16/32/64/128 beams) and solid-state LiDARs with a non-repetitive rosette pattern.

PRESETS names models of real sensors (checked against real clouds with core/sensor.py's
measure_sensor: studies/sensor_models/README.md).

A pose is a 4x4 T_world_sensor. Scans come back in the sensor frame, as (noisy, clean) pairs of
(M, 3) float64 arrays: clean points lie exactly on the mesh (used for overlap and tests), noisy
ones are what a real sensor would report.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .mesh import Scene


def _to_world(pose: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return pose[:3, 3], dirs @ np.ascontiguousarray(pose[:3, :3].T)


def _visible(scene: Scene, pose: np.ndarray, world_pts: np.ndarray, in_fov: np.ndarray,
             tol: float) -> np.ndarray:
    """in_fov points whose ray from the sensor hits nothing more than `tol` before them."""
    vis = np.zeros(len(world_pts), dtype=bool)
    idx = np.flatnonzero(in_fov)
    if len(idx):
        delta = world_pts[idx] - pose[:3, 3]
        dist = np.linalg.norm(delta, axis=1)
        t_hit = scene.cast(pose[:3, 3], delta / dist[:, None])
        vis[idx] = t_hit >= dist - tol
    return vis


@dataclass(frozen=True)
class DepthCamera:
    """Pinhole RGB-D-like depth sensor; frame x right, y down, z forward (OpenCV)."""

    width: int = 320
    height: int = 240
    hfov_deg: float = 60.0
    min_range: float = 0.3          # depth (z), metres
    max_range: float = 5.0
    # Kinect-style axial noise sigma(z) = a + b (z - 0.4)^2 (Nguyen et al. 2012), metres.
    noise_a: float = 0.0012
    noise_b: float = 0.0019
    dropout: float = 0.02           # share of pixels lost at random
    grazing_cos: float = 0.12       # returns at grazing incidence below this cosine are lost
    # 'kinect' (structured light, quadratic axial noise above), 'stereo' (active stereo such
    # as a RealSense D435: sigma = z^2 * subpixel / (focal * baseline)) or 'tof' (time of
    # flight: sigma ~ 1.5 mm + 0.1% z, plus flying pixels mixed across depth edges).
    noise_model: str = 'kinect'
    stereo_baseline: float = 0.05
    stereo_subpixel: float = 0.08
    flying_pixels: float = 0.5      # tof: share of depth-edge pixels that take a mixed depth

    @property
    def focal(self) -> float:
        return 0.5 * self.width / np.tan(np.radians(self.hfov_deg) / 2)

    def directions(self) -> np.ndarray:
        """(H*W, 3) rays in the camera frame with z = 1 (not unit); cached."""
        return _pinhole_rays(self.width, self.height, self.focal)

    def scan(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator):
        d = self.directions()
        norm = np.linalg.norm(d, axis=1)
        unit = d / norm[:, None]
        t = _cast_with_normals(scene, pose, unit, self.grazing_cos)
        z = t / norm                                 # depth = range * cos(angle to axis)
        keep = np.isfinite(z) & (z >= self.min_range) & (z <= self.max_range)
        keep &= rng.random(len(z)) >= self.dropout
        z_noisy = self._noisy_depth(z, keep, rng)
        z = z[keep]
        return d[keep] * z_noisy[:, None], d[keep] * z[:, None]

    def _noisy_depth(self, z: np.ndarray, keep: np.ndarray, rng) -> np.ndarray:
        """Noisy depth of the kept pixels; z is the full (H*W,) image (inf for misses)."""
        zk = z[keep]
        if self.noise_model == 'kinect':
            sigma = self.noise_a + self.noise_b * (zk - 0.4) ** 2
        elif self.noise_model == 'stereo':
            sigma = zk ** 2 * self.stereo_subpixel / (self.focal * self.stereo_baseline)
        elif self.noise_model == 'tof':
            sigma = 0.0015 + 0.001 * zk
        else:
            raise ValueError(f'unknown depth noise model {self.noise_model!r}: choose kinect, '
                             'stereo or tof')
        noisy = zk + sigma * rng.standard_normal(len(zk))
        if self.noise_model == 'tof' and self.flying_pixels > 0:
            # A pixel straddling a depth edge integrates both surfaces: a point in mid-air.
            img = z.reshape(self.height, self.width)
            right = np.full_like(img, np.inf)
            right[:, :-1] = img[:, 1:]
            with np.errstate(invalid='ignore'):        # inf - inf at missed pixels
                edge = (np.abs(img - right) > 0.1) & np.isfinite(right)
            edge = edge.ravel()[keep] & (rng.random(len(zk)) < self.flying_pixels)
            mix = rng.uniform(0.2, 0.8, int(edge.sum()))
            noisy[edge] = (1 - mix) * zk[edge] + mix * right.ravel()[keep][edge]
        return noisy

    def visible(self, scene: Scene, pose: np.ndarray, world_pts: np.ndarray,
                tol: float = 0.03) -> np.ndarray:
        """(P,) bool: which world points this camera at `pose` would observe."""
        p = (world_pts - pose[:3, 3]) @ np.ascontiguousarray(pose[:3, :3])
        z = p[:, 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            u = p[:, 0] / z * self.focal + self.width / 2
            v = p[:, 1] / z * self.focal + self.height / 2
        fov = (z >= self.min_range) & (z <= self.max_range)
        fov &= (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)
        return _visible(scene, pose, world_pts, fov, tol)


def hdl64_elevations() -> np.ndarray:
    """64 beam elevations (deg), denser upper block as on a Velodyne HDL-64E (KITTI)."""
    return np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])


def beam_elevations(beams: int) -> np.ndarray:
    """Beam elevations (deg) of common spinning LiDARs by beam count: VLP-16 (+-15),
    HDL-32E (+10.67..-30.67), HDL-64E (KITTI), OS1-128 (+-22.5)."""
    if beams == 16:
        return np.linspace(15.0, -15.0, 16)
    if beams == 32:
        return np.linspace(10.67, -30.67, 32)
    if beams == 64:
        return hdl64_elevations()
    if beams == 128:
        return np.linspace(22.5, -22.5, 128)
    raise ValueError(f'no beam pattern for {beams} beams: choose 16, 32, 64 or 128')


@dataclass(frozen=True)
class SpinningLidar:
    """Rotating LiDAR (64 beams by default); frame x forward, y left, z up (KITTI velodyne)."""

    azimuth_steps: int = 2048
    beams: int = 64
    min_range: float = 2.5          # the ego vehicle hides the closest returns
    max_range: float = 80.0
    noise: float = 0.02             # range noise sigma, metres
    dropout: float = 0.05
    grazing_cos: float = 0.03
    pattern: str = ''               # beam table: '' = beam_elevations(beams), 'ouster' = OS1

    @property
    def elevations(self) -> np.ndarray:
        return np.radians(_elevation_table(self.beams, self.pattern))

    def directions(self) -> np.ndarray:
        """(beams * azimuth_steps, 3) unit rays in the sensor frame; cached."""
        return _spinning_rays(self.azimuth_steps, self.beams, self.pattern)

    def scan(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator):
        return self._scan_rays(scene, pose, self.directions(), rng)

    def _scan_rays(self, scene: Scene, pose: np.ndarray, unit: np.ndarray,
                   rng: np.random.Generator):
        t = _cast_with_normals(scene, pose, unit, self.grazing_cos)
        keep = np.isfinite(t) & (t >= self.min_range) & (t <= self.max_range)
        keep &= rng.random(len(t)) >= self.dropout
        t = t[keep]
        clean = unit[keep] * t[:, None]
        noisy = unit[keep] * (t + self.noise * rng.standard_normal(len(t)))[:, None]
        return noisy, clean

    def visible(self, scene: Scene, pose: np.ndarray, world_pts: np.ndarray,
                tol: float = 0.1) -> np.ndarray:
        p = (world_pts - pose[:3, 3]) @ np.ascontiguousarray(pose[:3, :3])
        r = np.linalg.norm(p, axis=1)
        el = np.arcsin(np.clip(p[:, 2] / np.maximum(r, 1e-9), -1, 1))
        margin = np.radians(0.2)
        fov = (r >= self.min_range) & (r <= self.max_range)
        fov &= (el >= self.elevations.min() - margin) & (el <= self.elevations.max() + margin)
        return _visible(scene, pose, world_pts, fov, tol)


@dataclass(frozen=True)
class SolidStateLidar(SpinningLidar):
    """Forward-looking solid-state LiDAR (Livox Horizon-like: 81.7 x 25.1 deg field of view)
    with a non-repetitive rosette pattern whose phase changes from scan to scan."""

    hfov_deg: float = 81.7
    vfov_deg: float = 25.1
    points_per_scan: int = 24_000
    petals: float = 7.31            # rosette frequency ratio; irrational-ish: no repeats
    min_range: float = 1.0
    max_range: float = 90.0
    # visible(): 'rect' (|az|, |el| within the half fields of view, as training data was made)
    # or 'ellipse' (the rosette's true outline: Avia's circular field of view)
    fov_shape: str = 'rect'

    @property
    def elevations(self) -> np.ndarray:
        return np.radians(np.array([self.vfov_deg / 2, -self.vfov_deg / 2]))

    def directions(self, phase: float = 0.0) -> np.ndarray:
        t = np.linspace(0.0, 2 * np.pi * 37, self.points_per_scan, endpoint=False) + phase
        r = np.cos(self.petals * t)
        az = np.radians(self.hfov_deg / 2) * r * np.cos(t)
        el = np.radians(self.vfov_deg / 2) * r * np.sin(t)
        return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)

    def scan(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator):
        return self._scan_rays(scene, pose, self.directions(rng.uniform(0, 2 * np.pi)), rng)

    def visible(self, scene: Scene, pose: np.ndarray, world_pts: np.ndarray,
                tol: float = 0.1) -> np.ndarray:
        p = (world_pts - pose[:3, 3]) @ np.ascontiguousarray(pose[:3, :3])
        r = np.linalg.norm(p, axis=1)
        az = np.arctan2(p[:, 1], p[:, 0])
        el = np.arcsin(np.clip(p[:, 2] / np.maximum(r, 1e-9), -1, 1))
        fov = (r >= self.min_range) & (r <= self.max_range)
        ha, hv = np.radians(self.hfov_deg / 2), np.radians(self.vfov_deg / 2)
        if self.fov_shape == 'ellipse':
            fov &= (az / ha) ** 2 + (el / hv) ** 2 <= 1.0
        else:
            fov &= (np.abs(az) <= ha) & (np.abs(el) <= hv)
        return _visible(scene, pose, world_pts, fov, tol)


@lru_cache(maxsize=4)
def _pinhole_rays(width: int, height: int, focal: float) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays = np.stack([(u.ravel() - width / 2) / focal, (v.ravel() - height / 2) / focal,
                     np.ones(u.size)], 1)
    rays.setflags(write=False)
    return rays


def _elevation_table(beams: int, pattern: str) -> np.ndarray:
    if pattern == 'ouster':
        return ouster_os1_elevations(beams)
    if pattern:
        raise ValueError(f"unknown beam pattern {pattern!r}: choose '' or 'ouster'")
    return beam_elevations(beams)


@lru_cache(maxsize=8)
def _spinning_rays(azimuth_steps: int, beams: int = 64, pattern: str = '') -> np.ndarray:
    el = np.radians(_elevation_table(beams, pattern))
    az = np.linspace(-np.pi, np.pi, azimuth_steps, endpoint=False)
    e, a = np.meshgrid(el, az, indexing='ij')
    rays = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
    rays.setflags(write=False)
    return rays


def _cast_with_normals(scene: Scene, pose: np.ndarray, unit_dirs: np.ndarray,
                       grazing_cos: float) -> np.ndarray:
    """Hit distances along unit sensor-frame rays; grazing returns become inf."""
    import open3d as o3d

    origin, dirs = _to_world(pose, unit_dirs)
    rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], 1).astype(np.float32)
    ans = scene.caster.cast_rays(o3d.core.Tensor(rays), nthreads=1)
    t = ans['t_hit'].numpy().astype(np.float64)
    n = ans['primitive_normals'].numpy().astype(np.float64)
    cos = np.abs(np.einsum('ij,ij->i', n, dirs))
    t[cos < grazing_cos] = np.inf
    return t


@dataclass(frozen=True)
class FusedFragment:
    """Depth frames along a short camera path fused as 3DMatch fragments are (50 frames fused
    in a TSDF, whose surface is sampled on a 6 mm grid): the surface that some frame sees,
    sampled uniformly at about `grid` spacing (the mesh stands in for the TSDF's surface),
    so the cloud has no single viewpoint and one point spacing whatever the range. The path
    is fixed by the first pose (sideways along the camera's x axis, panning about its y
    axis), so visible() knows every frame. Points come back in the first frame's camera
    frame."""

    camera: DepthCamera = DepthCamera(dropout=0.0, max_range=3.5)   # 3DMatch: depth < ~3.5 m
    frames: int = 6
    path_m: float = 0.4             # sideways travel from the first frame to the last
    pan_deg: float = 20.0           # pan from the first frame to the last
    grid: float = 0.02
    # the TSDF averages every frame that saw a surface: the camera's noise sigma times this
    noise_factor: float = 0.2

    @property
    def max_range(self) -> float:
        return self.camera.max_range

    def poses(self, pose: np.ndarray) -> list[np.ndarray]:
        out = []
        for k in range(self.frames):
            f = k / max(self.frames - 1, 1)
            step = np.eye(4)
            a = np.radians(self.pan_deg * f)
            step[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
            step[0, 3] = self.path_m * f
            out.append(pose @ step)
        return out

    def scan(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator):
        """The mesh sampled uniformly (one point per grid^2 of area, as a TSDF's surface is)
        where some frame of the path sees it, with the camera's axial noise; in the first
        frame's camera frame."""
        world = _surface_samples(scene, self.grid, rng)
        near = np.linalg.norm(world - pose[:3, 3], axis=1) < self.camera.max_range + self.path_m
        world = world[near]
        seen = self.visible(scene, pose, world, tol=0.5 * self.grid)
        inv0 = np.linalg.inv(pose)
        clean = world[seen] @ inv0[:3, :3].T + inv0[:3, 3]
        r = np.linalg.norm(clean, axis=1)
        sigma = self.noise_factor * (self.camera.noise_a
                                     + self.camera.noise_b * (clean[:, 2] - 0.4) ** 2)
        scale = 1.0 + sigma * rng.standard_normal(len(r)) / np.maximum(r, 1e-9)
        noisy = clean * scale[:, None]
        return noisy, clean

    def visible(self, scene: Scene, pose: np.ndarray, world_pts: np.ndarray,
                tol: float = 0.03) -> np.ndarray:
        seen = np.zeros(len(world_pts), bool)
        for p in self.poses(pose):
            seen |= self.camera.visible(scene, p, world_pts, tol)
        return seen


def _surface_samples(scene: Scene, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Points uniformly on the scene's triangles, about one per spacing^2 of area."""
    v = scene.vertices[scene.triangles].astype(np.float64)        # (T, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    counts = np.floor(area / spacing ** 2 + rng.random(len(area))).astype(np.int64)
    tri = np.repeat(np.arange(len(area)), counts)
    a, b = rng.random(len(tri)), rng.random(len(tri))
    flip = a + b > 1.0
    a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
    t = v[tri]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def ouster_os1_elevations(beams: int = 64) -> np.ndarray:
    """Ouster OS1 beams: evenly spaced over a 33.2 deg (+-16.6) vertical field of view."""
    return np.linspace(16.6, -16.6, beams)


# Real sensors. Spinning: azimuth steps at 10 Hz (VLP-16 0.2 deg, HDL-32E 0.16 deg, HDL-64E
# 0.17 deg, OS1 in 1024 or 2048 mode), range noise sigma from the data sheets (+-3 cm VLP-16,
# +-2 cm HDL, ~1.5 cm OS1). Solid state: Livox Avia (70.4 deg circular field of view, ~24k
# points per 0.1 s frame at 240k points/s, sigma 2 cm) at a 5k-point frame as in the issue's
# walking data, and the Horizon (81.7 x 25.1 deg) of SolidStateLidar's defaults.
PRESETS = {
    'vlp16': SpinningLidar(beams=16, azimuth_steps=1800, noise=0.03),
    'hdl32': SpinningLidar(beams=32, azimuth_steps=2250, noise=0.02),
    'hdl64': SpinningLidar(beams=64, azimuth_steps=2048, noise=0.02),
    'os1_64': SpinningLidar(beams=64, azimuth_steps=1024, noise=0.015, pattern='ouster'),
    'os1_128': SpinningLidar(beams=128, azimuth_steps=1024, noise=0.015),
    'avia': SolidStateLidar(hfov_deg=70.4, vfov_deg=70.4, points_per_scan=5000, noise=0.02,
                            dropout=0.02, fov_shape='ellipse'),
    'avia_24k': SolidStateLidar(hfov_deg=70.4, vfov_deg=70.4, points_per_scan=24_000,
                                noise=0.02, dropout=0.02, fov_shape='ellipse'),
    'horizon': SolidStateLidar(noise=0.02),
    'kinect': DepthCamera(),
    'fused_fragment': FusedFragment(),
}
