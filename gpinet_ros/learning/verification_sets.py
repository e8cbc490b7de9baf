"""Labelled pairs for verification: hard positives and no-overlap pairs, by profile and split.

Everything is built deterministically from the bundled scans in data/ and the synthetic
generators, so nothing large is committed. Three splits that share no pair: 'calib' (the
logistic model of core/verification.py is fitted on it, benchmarks/fit_verification.py),
'test' (tests and benchmarks/bench_verification.py judge on it; two thresholds were changed
after a look at it, doc/results.md) and 'fresh' (held out: seeds, rotations, crops and MulRan
pair gaps that no fit or threshold ever saw; bench_verification.py --split fresh; nothing may
be tuned on it). 'calib_extra' adds calibration pairs from new seeds (rooms 700-769, streets
800-829, rotation and crop streams 2010-2040) on which the decision rules' thresholds
(degeneracy, ambiguity) were chosen with the 'calib' pairs (benchmarks/calib_decisions.py); the
logistic model was fitted on 'calib' alone.

Positives (T known): the 3DMatch pair whole, under random SO(3) rotations and cropped to
10-30% overlap; synthetic rooms (10-30% and 30-90% overlap); KITTI clip pairs, also with a
random yaw; MulRan keyframes 8-24 m apart (SLAM reference refined by GICP); synthetic streets.
No overlap (T None, only a rejection is right): 3DMatch fragment vs a KITTI scan, two
synthetic rooms, two synthetic streets, KITTI scans vs MulRan keyframes, bundled scans with
their overlapping region cropped away.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..core.geometry import (invert, make_transform, rotation_about_random_axis,
                             transform_points, uniform_rotation)
from ..core.resources import share_path

SPLITS = ('calib', 'calib_extra', 'test', 'fresh')


@dataclass
class LabelledPair:
    name: str
    profile: str
    src: np.ndarray                 # (N, 3) raw points, source frame
    tgt: np.ndarray
    T_target_source: np.ndarray | None  # None: the clouds do not overlap
    category: str                   # e.g. 'rotated', 'cropped', 'no_overlap'


# --- bundled data -----------------------------------------------------------------------------

def _read(path: Path) -> np.ndarray:
    from ..core.io import read_points
    return read_points(path)


def threedmatch() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = share_path('data', '3dmatch_redkitchen')
    T = np.loadtxt(d / 'gt_0_4.log', skiprows=1)
    return _read(d / 'cloud_bin_4.ply'), _read(d / 'cloud_bin_0.ply'), T


def kitti() -> tuple[list[np.ndarray], dict]:
    d = share_path('data', 'kitti_clip')
    scans = [_read(p) for p in sorted((d / 'velodyne').glob('*.bin'))]
    ref = json.loads((d / 'reference_poses.json').read_text())['pairs']
    return scans, {k: np.array(v) for k, v in ref.items()}


def kitti_pose(ref: dict, j: int, i: int) -> np.ndarray:
    """T mapping scan j into scan i's frame (i < j), chained from consecutive references."""
    T = np.eye(4)
    for k in range(i + 1, j + 1):
        T = T @ ref[f'{k}_to_{k - 1}']
    return T


def mulran() -> tuple[list[np.ndarray], np.ndarray]:
    d = share_path('data', 'mulran_kaist03')
    scans = [_read(p) for p in sorted((d / 'scans').glob('*.pcd'))]
    rows = np.loadtxt(d / 'slam_poses.txt').reshape(-1, 3, 4)
    P = np.tile(np.eye(4), (len(rows), 1, 1))
    P[:, :3, :] = rows
    return scans, P


def refine_reference(src: np.ndarray, tgt: np.ndarray, T0: np.ndarray) -> np.ndarray:
    """A SLAM reference (~0.3 m) tightened by coarse-to-fine GICP on 0.5 / 0.25 m voxels."""
    import small_gicp

    T = T0
    for voxel, dist in ((0.5, 2.0), (0.25, 0.75)):
        s, _ = small_gicp.preprocess_points(np.ascontiguousarray(src, np.float64), voxel)
        t, tree = small_gicp.preprocess_points(np.ascontiguousarray(tgt, np.float64), voxel)
        res = small_gicp.align(t, s, tree, init_T_target_source=T,
                               max_correspondence_distance=dist, num_threads=2)
        T = np.asarray(res.T_target_source)
    return T


# --- cropping -----------------------------------------------------------------------------------

def _overlap_mask(src: np.ndarray, tgt: np.ndarray, T: np.ndarray, radius: float) -> np.ndarray:
    import small_gicp

    cloud = small_gicp.PointCloud(np.ascontiguousarray(tgt, np.float64))
    tree = small_gicp.KdTree(cloud, num_threads=2)
    _, sq = tree.batch_knn_search(np.ascontiguousarray(transform_points(T, src)), 1,
                                  num_threads=2)
    return sq[:, 0] < radius ** 2


def crop_to_overlap(src: np.ndarray, tgt: np.ndarray, T: np.ndarray, lo: float, hi: float,
                    rng: np.random.Generator, radius: float) -> np.ndarray | None:
    """Source rows kept by a random half-space so that lo..hi of them overlap the target."""
    sub = src[rng.choice(len(src), min(len(src), 20000), replace=False)]
    ov = _overlap_mask(sub, tgt, T, radius)
    for _ in range(200):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        proj = sub @ d
        q = np.quantile(proj, rng.uniform(0.2, 0.7))
        keep = proj > q
        share = ov[keep].mean() if keep.any() else 0.0
        if lo <= share <= hi and keep.mean() > 0.25:
            return src[src @ d > q]
    return None


def crop_away_overlap(src: np.ndarray, tgt: np.ndarray, T: np.ndarray,
                      margin: float) -> np.ndarray:
    """Source without every point within `margin` of the target (under the truth)."""
    return src[~_overlap_mask(src, tgt, T, margin)]


def _rotated(src: np.ndarray, T: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Source rotated by R about its origin; the truth becomes T R^-1."""
    M = make_transform(R)
    return transform_points(M, src), T @ invert(M)


# --- the sets -----------------------------------------------------------------------------------

def _synthetic(profile: str, seed: int, overlap: tuple[float, float]):
    from .synthetic.pairs import generate_pair
    return generate_pair(profile, seed, overlap_range=overlap)


def _keep(name: str, want: set | None) -> bool:
    return want is None or name in want


def _rotated_3dmatch(src: np.ndarray, tgt: np.ndarray, T: np.ndarray, names: list[str],
                     draw_rotation, want: set | None) -> Iterator[LabelledPair]:
    """The 3DMatch pair with its source turned by one drawn rotation per name (drawn for every
    name, kept or not, so a subset of the names gives the same pairs)."""
    for name in names:
        R = draw_rotation()
        if _keep(name, want):
            s, Tk = _rotated(src, T, R)
            yield LabelledPair(name, 'indoor', s, tgt, Tk, 'rotated')


def indoor_pairs(split: str, want: set | None = None) -> Iterator[LabelledPair]:
    off = 0 if split == 'calib' else 1
    src, tgt, T = threedmatch()
    rng = np.random.default_rng(10 + off)
    if split == 'test' and _keep('3dmatch/4_to_0', want):
        yield LabelledPair('3dmatch/4_to_0', 'indoor', src, tgt, T, 'real')
    yield from _rotated_3dmatch(src, tgt, T, [f'3dmatch/so3_{k}' for k in range(2)],
                                lambda: rotation_about_random_axis(rng), want)
    for k in range(2):
        crop_rng = np.random.default_rng([30 + off, k])
        if _keep(f'3dmatch/crop_{k}', want):
            s = crop_to_overlap(src, tgt, T, 0.10, 0.30, crop_rng, 0.05)
            if s is not None:
                s2, Tk = _rotated(s, T, rotation_about_random_axis(crop_rng))
                yield LabelledPair(f'3dmatch/crop_{k}', 'indoor', s2, tgt, Tk, 'cropped')
    base = 100 if split == 'calib' else 200
    # 30-90% overlap only: the generator's rooms have a 90-degree symmetric layout, and at
    # 10-30% overlap a wrong 90-degree pose can fit the dense clouds better than the truth
    # (seed 101: 89% overlap against the truth's 30%): no verifier can call those.
    for k in range(4):
        if _keep(f'room/{base + k}', want):
            p = _synthetic('indoor', base + k, (0.3, 0.9))
            R = rotation_about_random_axis(np.random.default_rng(base + k))
            s, Tk = _rotated(p.src, p.T_target_source, R)
            yield LabelledPair(f'room/{base + k}', 'indoor', s, p.tgt, Tk, 'synthetic')
    # no overlap
    if _keep(f'3dmatch_vs_kitti/{off}', want):
        scans, _ = kitti()
        near = scans[off][np.linalg.norm(scans[off], axis=1) < 6.0]
        yield LabelledPair(f'3dmatch_vs_kitti/{off}', 'indoor', src if off else tgt, near,
                           None, 'no_overlap')
    rooms = f'rooms/{base + 10}_vs_{base + 11}'
    if _keep(rooms, want) or (split == 'test' and _keep('room/overlap_cropped', want)):
        a = _synthetic('indoor', base + 10, (0.3, 0.9))
        b = _synthetic('indoor', base + 11, (0.3, 0.9))
        if _keep(rooms, want):
            yield LabelledPair(rooms, 'indoor', a.src, b.tgt, None, 'no_overlap')
        if split == 'test' and _keep('room/overlap_cropped', want):
            yield LabelledPair('room/overlap_cropped', 'indoor',
                               crop_away_overlap(a.src, a.tgt, a.T_target_source, 0.3), a.tgt,
                               None, 'no_overlap')
    if split == 'calib' and _keep('3dmatch/overlap_cropped', want):
        yield LabelledPair('3dmatch/overlap_cropped', 'indoor',
                           crop_away_overlap(src, tgt, T, 0.3), tgt, None, 'no_overlap')


def outdoor_pairs(split: str, want: set | None = None) -> Iterator[LabelledPair]:
    off = 0 if split == 'calib' else 1
    scans, ref = kitti()
    for i in range(len(scans)):
        for j in range(i + 1, len(scans)):
            if (i + j) % 2 != off:
                continue
            T = kitti_pose(ref, j, i)
            if _keep(f'kitti/{j}_to_{i}', want):
                yield LabelledPair(f'kitti/{j}_to_{i}', 'outdoor', scans[j], scans[i], T,
                                   'real')
            if j - i <= 2 and _keep(f'kitti/{j}_to_{i}_yaw', want):
                R = rotation_about_random_axis(np.random.default_rng([20 + off, i, j]), 180.0,
                                               axis=np.array([0.0, 0.0, 1.0]))
                s, Tk = _rotated(scans[j], T, R)
                yield LabelledPair(f'kitti/{j}_to_{i}_yaw', 'outdoor', s, scans[i], Tk, 'yaw')
    ms, P = mulran()
    for i in range(off, len(ms), 2):
        for gap in (7, 12, 17):                 # ~8, 14, 20 m apart
            j = i + gap
            if j < len(ms) and _keep(f'mulran/{j}_to_{i}', want):
                T = refine_reference(ms[j], ms[i], invert(P[i]) @ P[j])
                yield LabelledPair(f'mulran/{j}_to_{i}', 'outdoor', ms[j], ms[i], T, 'far')
    base = 300 if split == 'calib' else 400
    for k in range(4):
        if _keep(f'street/{base + k}', want):
            p = _synthetic('outdoor', base + k, (0.2, 0.9))
            yield LabelledPair(f'street/{base + k}', 'outdoor', p.src, p.tgt, p.T_target_source,
                               'synthetic')
    # no overlap
    for k in range(3):
        i = 2 * k + off
        name = f'kitti_vs_mulran/{i}_{3 * k + off}'
        if _keep(name, want):
            yield LabelledPair(name, 'outdoor', scans[i], ms[(7 * k + 3 * off) % len(ms)],
                               None, 'no_overlap')
    streets = f'streets/{base + 10}_vs_{base + 11}'
    if _keep(streets, want):
        a = _synthetic('outdoor', base + 10, (0.2, 0.9))
        b = _synthetic('outdoor', base + 11, (0.2, 0.9))
        yield LabelledPair(streets, 'outdoor', a.src, b.tgt, None, 'no_overlap')
    # the clip with its overlap cropped away: ahead of scan i vs behind scan j
    i, j = off, off + 2
    if _keep(f'kitti/{j}_to_{i}_cropped', want):
        T = kitti_pose(ref, j, i)
        behind = scans[j][transform_points(T, scans[j])[:, 0] < -25.0]
        ahead = scans[i][scans[i][:, 0] > 5.0]
        yield LabelledPair(f'kitti/{j}_to_{i}_cropped', 'outdoor',
                           crop_away_overlap(behind, ahead, T, 2.0), ahead, None, 'no_overlap')


# --- the held-out 'fresh' split ----------------------------------------------------------------
# Seeds 500-599 (rooms), 600-699 (streets), 1000+ (rotations, crops) and MulRan gaps 4, 9, 14
# (calib/test use 100-299 / 300-499 / 10-31 and gaps 7, 12, 17). The KITTI clip and the 3DMatch
# pair are the same scans as in the other splits, under new rotations and crops.

def _try_synthetic(profile: str, seed: int, overlap: tuple[float, float]):
    try:
        return _synthetic(profile, seed, overlap)
    except ValueError:                  # the generator found no pair in range for this seed
        return None


def _indoor_positives(tag: str, seed: int, rotations: int, rooms: range,
                      want: set | None) -> Iterator[LabelledPair]:
    """Hard indoor positives of one stream: the 3DMatch pair under `rotations` uniform SO(3)
    rotations (generator seed), 6 crops to 10-30% overlap, each also rotated (seed + 20), and
    the synthetic rooms of the given seeds, 30-90% overlap as in the other splits, rotated
    (seed + 30). `tag` suffixes the 3DMatch names (f: fresh, c: calib_extra)."""
    src, tgt, T = threedmatch()
    rng = np.random.default_rng(seed)
    yield from _rotated_3dmatch(src, tgt, T, [f'3dmatch/so3_{tag}{k}' for k in range(rotations)],
                                lambda: uniform_rotation(rng), want)
    for k in range(6):
        crop_rng = np.random.default_rng([seed + 20, k])
        if _keep(f'3dmatch/crop_{tag}{k}', want):
            s = crop_to_overlap(src, tgt, T, 0.10, 0.30, crop_rng, 0.05)
            if s is not None:
                s2, Tk = _rotated(s, T, uniform_rotation(crop_rng))
                yield LabelledPair(f'3dmatch/crop_{tag}{k}', 'indoor', s2, tgt, Tk, 'cropped')
    for room in rooms:
        if _keep(f'room/{room}', want):
            p = _try_synthetic('indoor', room, (0.3, 0.9))
            if p is not None:
                R = uniform_rotation(np.random.default_rng([seed + 30, room]))
                s, Tk = _rotated(p.src, p.T_target_source, R)
                yield LabelledPair(f'room/{room}', 'indoor', s, p.tgt, Tk, 'synthetic')


def fresh_indoor_pairs(want: set | None = None) -> Iterator[LabelledPair]:
    src, tgt, _ = threedmatch()
    yield from _indoor_positives('f', 1010, 6, range(500, 524), want)
    # no overlap
    scans = None
    for i in range(2, 6):
        name = f'3dmatch_vs_kitti/{i}'
        if _keep(name, want):
            scans = scans or kitti()[0]
            near = scans[i][np.linalg.norm(scans[i], axis=1) < 6.0]
            yield LabelledPair(name, 'indoor', src if i % 2 else tgt, near, None, 'no_overlap')
    yield from _two_scenes('indoor', 'rooms', (540, 542, 544), (0.3, 0.9), want)
    for seed in (546, 547, 548):
        name = f'room/{seed}_overlap_cropped'
        if _keep(name, want):
            a = _try_synthetic('indoor', seed, (0.3, 0.9))
            rest = (crop_away_overlap(a.src, a.tgt, a.T_target_source, 0.3) if a is not None
                    else np.zeros((0, 3)))
            if len(rest) >= 1000:               # else the whole source overlapped
                yield LabelledPair(name, 'indoor', rest, a.tgt, None, 'no_overlap')


def _two_scenes(profile: str, kind: str, seeds: tuple[int, ...], overlap: tuple[float, float],
                want: set | None) -> Iterator[LabelledPair]:
    """No-overlap pairs: the source of the scene of each seed against the target of the next
    seed's scene."""
    for a_seed in seeds:
        name = f'{kind}/{a_seed}_vs_{a_seed + 1}'
        if _keep(name, want):
            a = _try_synthetic(profile, a_seed, overlap)
            b = _try_synthetic(profile, a_seed + 1, overlap)
            if a is not None and b is not None:
                yield LabelledPair(name, profile, a.src, b.tgt, None, 'no_overlap')


def _kitti_yaw_pairs(tag: str, seed: int, span: int,
                     want: set | None) -> Iterator[LabelledPair]:
    """KITTI clip pairs up to span - 1 scans apart, the source turned about z by a random yaw
    (generator seed); `tag` suffixes the names (f: fresh, c: calib_extra)."""
    scans, ref = kitti()
    for i in range(len(scans)):
        for j in range(i + 1, min(len(scans), i + span)):
            name = f'kitti/{j}_to_{i}_yaw_{tag}'
            if _keep(name, want):
                R = rotation_about_random_axis(np.random.default_rng([seed, i, j]), 180.0,
                                               axis=np.array([0.0, 0.0, 1.0]))
                s, Tk = _rotated(scans[j], kitti_pose(ref, j, i), R)
                yield LabelledPair(name, 'outdoor', s, scans[i], Tk, 'yaw')


def fresh_outdoor_pairs(want: set | None = None) -> Iterator[LabelledPair]:
    yield from _kitti_yaw_pairs('f', 1020, 4, want)
    scans, ref = kitti()
    ms, P = mulran()
    for gap in (4, 9, 14):                      # ~5, 11, 16 m apart
        for i in range(0, len(ms) - gap, 3):
            j = i + gap
            if _keep(f'mulran/{j}_to_{i}', want):
                T = refine_reference(ms[j], ms[i], invert(P[i]) @ P[j])
                yield LabelledPair(f'mulran/{j}_to_{i}', 'outdoor', ms[j], ms[i], T, 'far')
    for seed in range(600, 616):
        if _keep(f'street/{seed}', want):
            p = _try_synthetic('outdoor', seed, (0.2, 0.9))
            if p is not None:
                yield LabelledPair(f'street/{seed}', 'outdoor', p.src, p.tgt,
                                   p.T_target_source, 'synthetic')
    # no overlap
    for i, k in ((0, 10), (2, 14), (4, 18), (5, 2)):
        name = f'kitti_vs_mulran/{i}_{k}'
        if _keep(name, want):
            yield LabelledPair(name, 'outdoor', scans[i], ms[k], None, 'no_overlap')
    yield from _two_scenes('outdoor', 'streets', (620, 622, 624), (0.2, 0.9), want)
    for i in (2, 3):
        j = i + 2
        name = f'kitti/{j}_to_{i}_cropped'
        if _keep(name, want):
            T = kitti_pose(ref, j, i)
            behind = scans[j][transform_points(T, scans[j])[:, 0] < -25.0]
            ahead = scans[i][scans[i][:, 0] > 5.0]
            yield LabelledPair(name, 'outdoor', crop_away_overlap(behind, ahead, T, 2.0),
                               ahead, None, 'no_overlap')


# --- more calibration pairs ('calib_extra') ---------------------------------------------------
# Seeds 700-799 (rooms), 800-899 (streets), 2010-2040 (rotations, crops, yaws): disjoint from the
# calib/test (100-499, 10-31) and fresh (500-699, 1010-1040) streams. Only for choosing the
# decision rules' thresholds (benchmarks/calib_decisions.py), like 'calib'.

def extra_indoor_pairs(want: set | None = None) -> Iterator[LabelledPair]:
    yield from _indoor_positives('c', 2010, 4, range(700, 760), want)
    # no overlap
    yield from _two_scenes('indoor', 'rooms', (760, 762, 764), (0.3, 0.9), want)
    for seed in (766, 767, 768, 769):
        name = f'room/{seed}_overlap_cropped'
        if _keep(name, want):
            a = _try_synthetic('indoor', seed, (0.3, 0.9))
            rest = (crop_away_overlap(a.src, a.tgt, a.T_target_source, 0.3) if a is not None
                    else np.zeros((0, 3)))
            if len(rest) >= 1000:               # else the whole source overlapped
                yield LabelledPair(name, 'indoor', rest, a.tgt, None, 'no_overlap')


def extra_outdoor_pairs(want: set | None = None) -> Iterator[LabelledPair]:
    yield from _kitti_yaw_pairs('c', 2020, 3, want)
    for seed in range(800, 824):
        if _keep(f'street/{seed}', want):
            p = _try_synthetic('outdoor', seed, (0.2, 0.9))
            if p is not None:
                yield LabelledPair(f'street/{seed}', 'outdoor', p.src, p.tgt,
                                   p.T_target_source, 'synthetic')
    yield from _two_scenes('outdoor', 'streets', (824, 826, 828), (0.2, 0.9), want)


def labelled_pairs(profile: str, split: str,
                   names: set | None = None) -> Iterator[LabelledPair]:
    """The pairs of one profile and split; `names` builds only those."""
    if split not in SPLITS:
        raise ValueError(f'unknown split {split!r}: choose one of {SPLITS}')
    if profile == 'indoor':
        return {'fresh': fresh_indoor_pairs, 'calib_extra': extra_indoor_pairs}.get(
            split, lambda n: indoor_pairs(split, n))(names)
    if profile == 'outdoor':
        return {'fresh': fresh_outdoor_pairs, 'calib_extra': extra_outdoor_pairs}.get(
            split, lambda n: outdoor_pairs(split, n))(names)
    raise ValueError(f'unknown profile {profile!r}')


# --- labelled candidate poses (what the verifier is fitted and judged on) -----------------------

@dataclass
class JudgedPose:
    pair: str
    category: str
    source: str                     # 'hypothesis' (NSM, refined), 'truth+icp', 'perturbed'
    measurements: dict
    correct: bool
    confidence: float
    transform: np.ndarray


def is_correct(T: np.ndarray, T_true: np.ndarray | None, max_deg: float, max_m: float) -> bool:
    from ..core.geometry import pose_errors

    if T_true is None:
        return False
    d_rot, d_trans = pose_errors(T, T_true)
    return d_rot < max_deg and d_trans < max_m


def observable(reg, src, tgt, T_true: np.ndarray) -> tuple[bool, float]:
    """Whether the true pose can be recovered from the geometry, judged with the truth and
    not with the verifier or core/degeneracy.py: ICP is started at the truth shifted by
    2/3 of refine.max_correspondence_distance (0.1 m indoor, 0.67 m outdoor), both ways, along
    the weakest translation direction of each cloud's normals; the pose is observable when
    every run ends within half that shift of ICP started at the truth itself. A floor+wall
    fragment slides along its edge and fails; a corner comes back. Returns (observable,
    worst distance in metres). src / tgt: the pipeline's CloudFeatures."""
    T_true = np.asarray(T_true, np.float64)
    shift = 2.0 / 3.0 * reg.config.refine.max_correspondence_distance
    home, _ = reg._icp(src, tgt, T_true)
    worst = 0.0
    for f, R in ((src, T_true[:3, :3]), (tgt, np.eye(3))):
        _, vectors = np.linalg.eigh(f.normals.T @ f.normals)
        e = R @ vectors[:, 0]
        for sign in (1.0, -1.0):
            T, _ = reg._icp(src, tgt, make_transform(np.eye(3), sign * shift * e) @ T_true)
            worst = max(worst, float(np.linalg.norm(T[:3, 3] - home[:3, 3])))
    return worst < 0.5 * shift, worst


def candidates(reg, pair: LabelledPair, rng: np.random.Generator, hypotheses: int = 6,
               perturbations: int = 4, features=None) -> list[JudgedPose]:
    """Poses the verifier must judge on one pair, each refined like the pipeline's: the best
    distinct NSM hypotheses, the truth after ICP, and the truth perturbed far enough to be
    wrong, then ICP (a wrong local minimum). Labelled by the success thresholds."""
    from ..core.correspondences import correspondence_xyz, match_features
    from ..core.hypotheses import distinct_order, estimate_pose, refine_hypothesis
    from ..core.verification import verify

    cfg = reg.config
    eff = cfg.effort
    src, tgt = features or (reg.features(pair.src), reg.features(pair.tgt))
    poses: list[tuple[str, np.ndarray]] = []
    corr = correspondence_xyz(src, tgt, match_features(src, tgt))
    if len(corr) >= 3:
        est = estimate_pose(corr, cfg.nsm)
        order = distinct_order(est.hypotheses, est.support, eff.distinct_deg, eff.distinct_m)
        poses += [('hypothesis', refine_hypothesis(corr, est.hypotheses[i], cfg.nsm))
                  for i in order[:hypotheses]]
    T_true = pair.T_target_source
    if T_true is not None:
        poses.append(('truth+icp', T_true))
        for _ in range(perturbations):
            angle = rng.uniform(2.0, 6.0) * eff.distinct_deg
            R = rotation_about_random_axis(rng, min(angle, 180.0))
            shift = rng.normal(size=3)
            shift *= rng.uniform(1.5, 5.0) * eff.distinct_m / np.linalg.norm(shift)
            P = make_transform(R, shift)
            poses.append(('perturbed', P @ T_true))
    out = []
    for source, T in poses:
        T_icp, _ = reg._icp(src, tgt, T)
        v = verify(src, tgt, T_icp, reg.verify_params)
        out.append(JudgedPose(pair.name, pair.category, source, v.measurements,
                              is_correct(T_icp, T_true, eff.distinct_deg, eff.distinct_m),
                              v.confidence, T_icp))
    return out
