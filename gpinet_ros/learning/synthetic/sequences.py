"""Scan sequences with ground-truth trajectories through the synthetic scenes, by seed.

Three sensor classes, each moving along a smooth path with turns at its sensor's rate:

- ``street16``: a 16-beam spinning LiDAR on a car driving a street at ~9 m/s, 10 Hz, with
  lane changes (outdoor.py streets);
- ``corridor_solid``: a forward-looking solid-state rosette LiDAR (Livox Avia class: 70 deg
  field of view, ~5k points per scan) carried at walking speed (1.2 m/s) down an office
  corridor, a U-turn at its end (45 deg/s at most) and back, one scan every 0.5 s as in
  issue 26's sequence (indoor.py corridors);
- ``room_solid``: the same solid-state LiDAR walked round a furnished room (indoor.py rooms);
- ``street_solid``: the same solid-state LiDAR carried down a street at 1.4 m/s, 2 Hz;
- ``room_depth``: a depth camera walked at 0.7 m/s around a furnished room at 10 Hz, looking
  left and right as it goes (indoor.py rooms).

Poses are T_world_sensor; scans are in the sensor frame (noisy returns, float64). Nothing is
cached: a sequence is ray-cast in memory in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import indoor, outdoor
from .mesh import rot_z
from .sensors import DepthCamera, SolidStateLidar, SpinningLidar


@dataclass
class Sequence:
    """Scans of one sensor along a known trajectory."""

    name: str
    sensor: object
    scans: list                 # (N_k, 3) float64 arrays, sensor frame
    poses: list                 # (4, 4) T_world_sensor of each scan
    stamps: list                # seconds from the first scan
    profile: str                # the config profile that fits the sensor ('indoor', 'outdoor')

    @property
    def period(self) -> float:
        return float(np.median(np.diff(self.stamps)))

    def relative(self) -> list[np.ndarray]:
        """Ground-truth steps: T_{k-1,k} = inv(P_{k-1}) P_k for k = 1..n-1."""
        return [np.linalg.inv(a) @ b for a, b in zip(self.poses[:-1], self.poses[1:])]

    def path_length(self) -> float:
        return float(sum(np.linalg.norm(T[:3, 3]) for T in self.relative()))


def arc_samples(polyline: np.ndarray, speed: float, rate: float, count: int,
                max_yaw_rate: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """`count` samples, one every 1/rate s, along a dense 2-D polyline walked at `speed`
    (m/s), slowing down where the path bends so that the heading turns no faster than
    `max_yaw_rate` (rad/s), as a walker or driver does. Returns the (count, 2) positions and
    the heading (rad) of the path there. ValueError when the path is too short."""
    d = np.diff(polyline, axis=0)
    seg = np.linalg.norm(d, axis=1)
    keep = seg > 1e-9
    d, seg = d[keep], seg[keep]
    s = np.concatenate([[0.0], np.cumsum(seg)])
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    heading = np.concatenate([heading, heading[-1:]])
    # curvature per vertex, smoothed over ~0.3 m so that polyline kinks do not count
    kappa = np.abs(np.gradient(heading, s))
    width = max(1, int(0.3 / max(np.median(seg), 1e-6)))
    kappa = np.convolve(kappa, np.ones(width) / width, mode='same')
    v = np.minimum(speed, max_yaw_rate / np.maximum(kappa, 1e-9))
    t = np.concatenate([[0.0], np.cumsum(seg / (0.5 * (v[:-1] + v[1:])))])
    want = np.arange(count) / rate
    if want[-1] > t[-1]:
        raise ValueError(f'path of {s[-1]:.1f} m lasts {t[-1]:.1f} s, shorter than {count} '
                         f'samples at {rate:g} Hz')
    at = np.interp(want, t, s)
    xy = np.stack([np.interp(at, s, polyline[np.r_[True, keep], i]) for i in range(2)], 1)
    return xy, np.interp(at, s, heading)


def _ray_cast(name, sensor, scene, poses, seed, profile, rate) -> Sequence:
    scans = []
    for k, pose in enumerate(poses):
        noisy, _ = sensor.scan(scene, pose, np.random.default_rng([seed, k]))
        scans.append(noisy)
    return Sequence(name, sensor, scans, list(poses), [k / rate for k in range(len(poses))],
                    profile)


def _street(name: str, sensor, seed: int, scans: int, speed: float, rate: float) -> Sequence:
    """`sensor` on a car (or carried) along a street, changing lanes (S-curves)."""
    rng = np.random.default_rng(seed)
    scene, st = outdoor.outdoor_scene(rng)
    length = speed * scans / rate
    x = np.linspace(-length / 2 - 5, length / 2 + 5, 4000)
    lane = 0.35 * (st.road_half - 1.5)
    y = lane * np.sin(2 * np.pi * x / rng.uniform(35.0, 50.0))     # a lane change every ~20 m
    xy, yaw = arc_samples(np.stack([x, y], 1), speed, rate, scans, np.radians(45.0))
    mount = np.random.default_rng([seed, 1 << 20])                 # mount vibration (roll)
    poses = [outdoor.lidar_pose(st, px, py, a, mount) for (px, py), a in zip(xy, yaw)]
    return _ray_cast(name, sensor, scene, poses, seed, 'outdoor', rate)


def street16(seed: int = 0, scans: int = 120, speed: float = 9.0,
             rate: float = 10.0) -> Sequence:
    """A VLP-16-class LiDAR on a car driving along a street at 9 m/s."""
    return _street('street16', SpinningLidar(beams=16, azimuth_steps=1800, max_range=100.0),
                   seed, scans, speed, rate)


def street_solid(seed: int = 0, scans: int = 60, speed: float = 1.4,
                 rate: float = 2.0) -> Sequence:
    """The solid-state LiDAR of corridor_solid carried down a street at walking speed."""
    return _street('street_solid', AVIA_LIKE, seed, scans, speed, rate)


# Livox Avia class: 70.4 deg circular field of view, ~5k returns per 0.5 s frame here
AVIA_LIKE = SolidStateLidar(hfov_deg=70.4, vfov_deg=70.4, points_per_scan=5000,
                            min_range=0.3, max_range=60.0)


def _level_poses(xy: np.ndarray, yaw: np.ndarray, height: np.ndarray) -> list[np.ndarray]:
    """T_world_sensor of a level sensor (x forward, z up) at each position and heading."""
    poses = []
    for (px, py), a, z in zip(xy, yaw, height):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rot_z(a), (px, py, z)
        poses.append(T)
    return poses


def _u_turn_walk(length: float, width: float, radius: float) -> np.ndarray:
    """Down the middle of a corridor along +x, a U-turn of `radius` at the far end, back."""
    y0 = width / 2 - radius
    out = np.linspace([0.6, y0], [length - 0.6 - radius, y0], 400)
    a = np.linspace(-np.pi / 2, np.pi / 2, 200)
    cx = length - 0.6 - radius
    turn = np.stack([cx + radius * np.cos(a), width / 2 + radius * np.sin(a)], 1)
    back = np.linspace([cx, width / 2 + radius], [0.6, width / 2 + radius], 400)
    return np.concatenate([out, turn[1:], back[1:]])


def corridor_solid(seed: int = 0, scans: int = 60, speed: float = 1.2,
                   rate: float = 2.0) -> Sequence:
    """A hand-held solid-state LiDAR (70 deg field of view) walked down a corridor and back."""
    rng = np.random.default_rng(seed)
    for _ in range(50):                          # a corridor long enough for the walk
        scene, room = indoor.corridor_scene(rng)
        radius = min(0.45, room.depth / 2 - 0.45)
        path = _u_turn_walk(room.width, room.depth, radius)
        try:        # turning round at 45 deg/s at most, slowing down for it
            xy, yaw = arc_samples(path, speed, rate, scans, np.radians(45.0))
            break
        except ValueError:
            continue
    else:
        raise ValueError(f'no corridor fits {scans} scans at {speed} m/s and {rate} Hz')
    height = 1.3 + 0.02 * np.sin(2 * np.pi * np.arange(scans) / rate / 0.55)  # gait bob
    return _ray_cast('corridor_solid', AVIA_LIKE, scene, _level_poses(xy, yaw, height), seed,
                     'indoor', rate)


def _room_loop(rng, scans: int, speed: float, rate: float, height: float,
               clearance: float):
    """A furnished room and a walk round an ellipse about its centre (45 deg/s at most);
    rooms whose furniture blocks the loop are drawn again. (scene, xy, yaw)."""
    for _ in range(100):
        scene, room = indoor.indoor_scene(rng)
        ax, ay = room.width / 2 - 1.0, room.depth / 2 - 1.0
        if min(ax, ay) < 0.8:
            continue
        t = np.linspace(0, 2 * np.pi, 2000)
        loop = np.stack([room.width / 2 + ax * np.cos(t), room.depth / 2 + ay * np.sin(t)], 1)
        loop = np.concatenate([loop] + [loop[1:]] * 5)       # round as often as the walk lasts
        try:
            xy, yaw = arc_samples(loop, speed, rate, scans, np.radians(45.0))
        except ValueError:
            continue
        if scene.distance(np.column_stack([xy, np.full(len(xy), height)])).min() > clearance:
            return scene, xy, yaw
    raise ValueError(f'no room with a free loop for {scans} scans')


def room_depth(seed: int = 0, scans: int = 120, speed: float = 0.7,
               rate: float = 10.0) -> Sequence:
    """A depth camera walked round a furnished room, turning to look left and right."""
    scene, xy, yaw = _room_loop(np.random.default_rng(seed), scans, speed, rate, 1.45, 0.35)
    look = np.radians(25.0) * np.sin(2 * np.pi * np.arange(scans) / rate / 5.0)
    poses = [indoor.camera_pose((px, py, 1.45), a + b, np.radians(-15.0))
             for (px, py), a, b in zip(xy, yaw, look)]
    return _ray_cast('room_depth', DepthCamera(), scene, poses, seed, 'indoor', rate)


def room_solid(seed: int = 0, scans: int = 60, speed: float = 1.2,
               rate: float = 2.0) -> Sequence:
    """The hand-held solid-state LiDAR of corridor_solid walked round a furnished room."""
    scene, xy, yaw = _room_loop(np.random.default_rng(seed), scans, speed, rate, 1.3, 0.35)
    height = 1.3 + 0.02 * np.sin(2 * np.pi * np.arange(scans) / rate / 0.55)
    return _ray_cast('room_solid', AVIA_LIKE, scene, _level_poses(xy, yaw, height), seed,
                     'indoor', rate)


SEQUENCES = {
    'street16': street16,
    'corridor_solid': corridor_solid,
    'room_solid': room_solid,
    'street_solid': street_solid,
    'room_depth': room_depth,
}


def make_sequence(name: str, seed: int = 0, scans: int | None = None) -> Sequence:
    """One of SEQUENCES by name (its default length unless `scans` is given)."""
    if name not in SEQUENCES:
        raise ValueError(f'unknown sequence {name!r}: choose one of {sorted(SEQUENCES)}')
    return SEQUENCES[name](seed) if scans is None else SEQUENCES[name](seed, scans)
