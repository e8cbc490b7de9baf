"""Labelled pairs per sensor class, at walking and driving speeds, by split.

Classes (CLASSES): spinning LiDARs of 16 / 32 / 64 / 128 beams, a solid-state rosette LiDAR
(Livox Avia class: 70 deg circular field of view, 5k points per scan), single depth-camera
frames and fused RGB-D fragments (synthetic/sensors.py PRESETS). Motions (MOTIONS): walking
(1.5 m/s, scans 0.5 s apart: 0.75 m), driving (10 m/s, 0.1 s: 1 m) and driving with dropped
scans (0.5-1 s: 5-10 m), each with a yaw change drawn from a turn rate; LiDARs walk in a
building (solid-state, spinning) or a street (spinning), cameras in rooms. Positives carry the
true pose; no-overlap pairs are two scenes of the class. Real pairs join their class: KITTI
HDL-64 and MulRan OS1-64 pairs the 64-beam class, the 3DMatch pair the fused class (its
truth; the KITTI and MulRan references as in verification_sets). The Livox pair has no truth:
livox_pair() gives it apart, to be judged by eye.

Splits 'calib' and 'test' use disjoint seeds (calib 30000 + ..., test 40000 + ...) and the
real pairs alternate between them as in verification_sets. Deterministic by seed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..core.geometry import invert
from .verification_sets import (LabelledPair, kitti, kitti_pose, mulran, refine_reference,
                                threedmatch)

SPLITS = ('calib', 'test')


@dataclass(frozen=True)
class Motion:
    name: str
    speed: float                # m/s
    gap: tuple                  # (lo, hi) s between the two scans
    turn_deg_s: float           # yaw rate sigma, deg/s


MOTIONS = {m.name: m for m in (
    Motion('walk', 1.5, (0.5, 0.5), 30.0),
    Motion('drive', 10.0, (0.1, 0.1), 10.0),
    Motion('drive_gap', 10.0, (0.5, 1.0), 10.0),
)}


@dataclass(frozen=True)
class SensorClass:
    name: str
    sensor: str                 # key of synthetic.sensors.PRESETS
    profile: str                # today's preset for this kind of data (the baseline)
    plan: tuple                 # ((motion, where, count), ...) positives per split
    no_overlap: int = 2


# where: 'street' (outdoor scenes), 'building' (corridor / warehouse), 'room' (furnished)
CLASSES = {c.name: c for c in (
    SensorClass('spin16', 'vlp16', 'outdoor',
                (('walk', 'street', 2), ('drive', 'street', 4), ('drive_gap', 'street', 4))),
    SensorClass('spin32', 'hdl32', 'outdoor',
                (('walk', 'street', 2), ('drive', 'street', 4), ('drive_gap', 'street', 4))),
    SensorClass('spin64', 'hdl64', 'outdoor',
                (('walk', 'building', 2), ('drive', 'street', 3), ('drive_gap', 'street', 3))),
    SensorClass('spin128', 'os1_128', 'outdoor',
                (('walk', 'street', 2), ('drive', 'street', 4), ('drive_gap', 'street', 4))),
    SensorClass('solid_state', 'avia', 'outdoor',
                (('walk', 'building', 6), ('drive', 'street', 3), ('drive_gap', 'street', 2))),
    SensorClass('depth_frame', 'kinect', 'indoor', (('walk', 'room', 8),)),
    SensorClass('fused_fragment', 'fused_fragment', 'indoor', (('walk', 'room', 8),)),
)}

MIN_POINTS = 1000               # fewer returns: draw another pose
MIN_OVERLAP = 0.1               # positives overlap at least this much (pairs.pair_overlap)
# The camera frame of indoor.camera_pose (x right, y down, z forward) to a LiDAR's (x
# forward, y left, z up): T_world_lidar = T_world_cam @ CAM_TO_LIDAR.
CAM_TO_LIDAR = np.eye(4)
CAM_TO_LIDAR[:3, :3] = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]


def _sensor(cls: SensorClass):
    from .synthetic.sensors import PRESETS
    return PRESETS[cls.sensor]


def _is_camera(cls: SensorClass) -> bool:
    return cls.name in ('depth_frame', 'fused_fragment')


def _scene(where: str, rng: np.random.Generator):
    from .synthetic import indoor, outdoor
    if where == 'street':
        return outdoor.outdoor_scene(rng, repetitive=bool(rng.random() < 0.3))
    if where == 'building':
        return (indoor.corridor_scene if rng.random() < 0.5 else indoor.warehouse_scene)(rng)
    return indoor.indoor_scene(rng)


def _first_pose(cls: SensorClass, where: str, scene, layout, rng):
    from .synthetic import indoor, outdoor
    if where == 'street':
        found = outdoor.sample_lidar(scene, layout, rng)
        return found[0] if found else None
    pose = indoor.sample_camera(scene, layout, rng)
    if pose is None or _is_camera(cls):
        return pose
    return pose @ CAM_TO_LIDAR


def _moved(pose: np.ndarray, forward: np.ndarray, distance: float, yaw: float,
           rng: np.random.Generator) -> np.ndarray:
    """`pose` moved `distance` along its horizontal heading (a little sideways drift) and
    turned by `yaw` about the world z axis."""
    from .synthetic.mesh import rot_z
    heading = forward.copy()
    heading[2] = 0.0
    heading /= max(np.linalg.norm(heading), 1e-9)
    side = np.array([-heading[1], heading[0], 0.0])
    out = pose.copy()
    out[:3, :3] = rot_z(yaw) @ pose[:3, :3]
    out[:3, 3] = pose[:3, 3] + distance * heading + rng.normal(0, 0.05 * distance) * side
    return out


def _second_pose(cls: SensorClass, motion: Motion, where: str, scene, layout, pose, rng):
    gap = rng.uniform(*motion.gap)
    distance = motion.speed * gap
    yaw = np.radians(rng.normal(0.0, motion.turn_deg_s * gap))
    forward = pose[:3, 2] if _is_camera(cls) else pose[:3, 0]
    out = _moved(pose, forward, distance, yaw, rng)
    if where == 'street':
        return out
    p = out[:3, 3]
    inside = (0.25 < p[0] < layout.width - 0.25 and 0.25 < p[1] < layout.depth - 0.25)
    return out if inside and scene.distance(p[None])[0] > 0.25 else None


def _pair(cls: SensorClass, motion: Motion, where: str, seed: int, tries: int = 12):
    """(src, tgt, T_target_source, overlap) of one scene; None when no pose pair fits."""
    from .synthetic.pairs import _Fragment, pair_overlap
    rng = np.random.default_rng(seed)
    sensor = _sensor(cls)
    profile = 'indoor' if where != 'street' else 'outdoor'
    for _ in range(tries):
        scene, layout = _scene(where, rng)
        pose_a = _first_pose(cls, where, scene, layout, rng)
        if pose_a is None:
            continue
        pose_b = _second_pose(cls, motion, where, scene, layout, pose_a, rng)
        if pose_b is None:
            continue
        (na, ca), (nb, cb) = sensor.scan(scene, pose_a, rng), sensor.scan(scene, pose_b, rng)
        if min(len(na), len(nb)) < MIN_POINTS:
            continue
        ov = pair_overlap(scene, sensor, _Fragment(na, ca, [pose_a]),
                          _Fragment(nb, cb, [pose_b]), profile, rng)
        if ov >= MIN_OVERLAP:
            return na, nb, invert(pose_b) @ pose_a, ov
    return None


def _seed(split: str, cls_index: int, k: int) -> int:
    return (30000 if split == 'calib' else 40000) + 1000 * cls_index + k


def synthetic_pairs(name: str, split: str) -> Iterator[LabelledPair]:
    """The synthetic pairs of one class and split: positives by plan, then no-overlap."""
    cls = CLASSES[name]
    index = list(CLASSES).index(name)
    k = 0
    for motion_name, where, count in cls.plan:
        for _ in range(count):
            k += 1
            found = _pair(cls, MOTIONS[motion_name], where, _seed(split, index, k))
            if found is not None:
                src, tgt, T, ov = found
                yield LabelledPair(f'{name}/{motion_name}_{where}/{k}', cls.profile, src, tgt,
                                   T, f'{motion_name} (overlap {ov:.2f})')
    where = cls.plan[0][1]
    for j in range(cls.no_overlap):
        a = _pair(cls, MOTIONS[cls.plan[0][0]], where, _seed(split, index, 500 + 2 * j))
        b = _pair(cls, MOTIONS[cls.plan[0][0]], where, _seed(split, index, 501 + 2 * j))
        if a is not None and b is not None:
            yield LabelledPair(f'{name}/no_overlap/{j}', cls.profile, a[0], b[1], None,
                               'no_overlap')


def bundled_class_pairs(name: str, split: str) -> Iterator[LabelledPair]:
    """The bundled real pairs of a class: KITTI and MulRan (spin64), 3DMatch (fused)."""
    off = 0 if split == 'calib' else 1
    if name == 'spin64':
        scans, ref = kitti()
        for i in range(off, len(scans) - 1, 2):          # 0.1 s apart: driving
            yield LabelledPair(f'spin64/real/kitti_{i + 1}_to_{i}', 'outdoor', scans[i + 1],
                               scans[i], kitti_pose(ref, i + 1, i), 'real drive')
        ms, P = mulran()
        for i in range(off, len(ms) - 4, 8):             # keyframes ~5 m apart
            j = i + 4
            T = refine_reference(ms[j], ms[i], invert(P[i]) @ P[j])
            yield LabelledPair(f'spin64/real/mulran_{j}_to_{i}', 'outdoor', ms[j], ms[i], T,
                               'real drive_gap')
    elif name == 'fused_fragment' and split == 'test':
        src, tgt, T = threedmatch()
        yield LabelledPair('fused_fragment/real/3dmatch_4_to_0', 'indoor', src, tgt, T,
                           'real fused')


def sensor_pairs(name: str, split: str, real: bool = True) -> Iterator[LabelledPair]:
    """All labelled pairs of one sensor class and split (synthetic, then real)."""
    if name not in CLASSES:
        raise ValueError(f'unknown sensor class {name!r}: choose one of {tuple(CLASSES)}')
    if split not in SPLITS:
        raise ValueError(f'unknown split {split!r}: choose one of {SPLITS}')
    yield from synthetic_pairs(name, split)
    if real:
        yield from bundled_class_pairs(name, split)


def livox_pair(directory) -> tuple[np.ndarray, np.ndarray] | None:
    """(source, target) of the bundled Livox sample (no truth), or None when absent."""
    from pathlib import Path

    from ..core.io import read_points
    d = Path(directory)
    files = [d / 'source.pcd', d / 'target.pcd']
    if not all(f.is_file() for f in files):
        return None
    return read_points(files[0]), read_points(files[1])


def class_summary(name: str) -> dict:
    """The class's sensor preset and plan, for tables."""
    cls = CLASSES[name]
    return dict(dataclasses.asdict(cls), sensor_model=repr(_sensor(cls)))
