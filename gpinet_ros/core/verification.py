"""Verification: a registration result judged on the dense (voxelised) clouds of both sides.

FPFH inlier counts are sparse evidence: correct LiDAR poses 20 m apart carry a handful of
inliers, and a wrong pose in a repetitive scene can carry dozens. The dense clouds say more:
under a correct pose a large share of each cloud has a partner in the other at the sensor's
noise scale, the pairs sit tight (most well inside the radius), their normals agree, and no
source point lies in space the target sensor saw through (free space). Under a wrong pose the
chance partners spread out over the radius, normals disagree, and structures land in free
space. These measurements go into a small logistic model whose coefficients are fitted
offline on labelled pairs (benchmarks/fit_verification.py) and stored below as constants.

Everything runs on the clouds and small_gicp KD-trees that the front end already built
(CloudFeatures.icp), on a fixed-stride subsample of at most acceptance.max_verify_points
points per direction.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .config import GPINetConfig
from .degeneracy import slide_test
from .features import CloudFeatures
from .geometry import invert, transform_points
from .refine import worker_threads

# Logistic model: confidence = sigmoid(b0 + sum_i b_i * x_i), x from model_inputs().
# Fitted by `python benchmarks/fit_verification.py` on the calibration pairs (never on the test
# pairs); rerun it and paste its output here when the measurements change. The measurements
# move together (a tight fit has agreeing normals and tight structure points), so single weights
# can come out negative with the others positive: judge the model by its calibration on pairs it
# was not fitted on (`python benchmarks/heldout_calibration.py`), not weight by weight.
FEATURE_NAMES = ('overlap', 'tight_share', 'normal_agreement', 'free_space_violation',
                 'structure_tight_share')
COEFFICIENTS = {   # (b0, then one per FEATURE_NAMES entry)
    # 106 poses (32 correct) of the indoor calib split
    'indoor': (-9.738, 4.335, 3.695, 1.316, -1.595, 6.775),
    # 327 poses (170 correct) of the outdoor calib split
    'outdoor': (-12.139, 7.051, 5.345, -1.307, -5.230, 9.550),
}


@dataclass(frozen=True)
class Verification:
    """Judgement of one pose T_target_source on the dense clouds."""

    confidence: float            # 0..1, probability that the pose is right (calibrated)
    accepted: bool               # confidence >= acceptance.min_confidence and not degenerate
    reason: str                  # '' when accepted, else why (with the numbers)
    measurements: dict = field(default_factory=dict)   # name -> float, see verify()
    time_ms: float = 0.0


def _stride_sample(n: int, limit: int) -> np.ndarray:
    """Deterministic subsample: every k-th row, at most `limit` rows."""
    step = max(1, math.ceil(n / max(1, limit)))
    return np.arange(0, n, step)


def _nearest(tree, query: np.ndarray, num_threads: int) -> tuple[np.ndarray, np.ndarray]:
    """(index, distance) of each query point's nearest neighbour in a small_gicp KdTree."""
    idx, sq = tree.batch_knn_search(np.ascontiguousarray(query, dtype=np.float64), 1,
                                    num_threads=num_threads)
    return idx[:, 0].astype(np.int64), np.sqrt(np.maximum(sq[:, 0], 0.0))


def _direction(cloud: CloudFeatures, T: np.ndarray, other: CloudFeatures, rows: np.ndarray,
               moved: np.ndarray, radius: float, threads: int) -> dict:
    """Overlap, tightness and normal agreement (all pairs and those of structure points) of
    the cloud's sampled rows (`moved`: those rows moved by T) against `other`."""
    idx, dist = _nearest(other.icp.tree, moved, threads)
    close = dist < radius
    n = int(close.sum())
    if n == 0:
        return {'overlap': 0.0, 'matched': 0, 'sq_sum': 0.0, 'tight': 0, 'normal_sum': 0.0,
                's_matched': 0, 's_tight': 0}
    d, paired = dist[close], rows[close]
    tight = d < 0.5 * radius
    structure = cloud.structure_of(paired)        # only the paired rows pay the 8-NN
    n_moved = np.take(cloud.normals, paired, axis=0) @ T[:3, :3].T
    dots = np.abs(np.einsum('ij,ij->i', n_moved, np.take(other.normals, idx[close], axis=0)))
    return {'overlap': n / len(rows), 'matched': n, 'sq_sum': float((d ** 2).sum()),
            'tight': int(tight.sum()), 'normal_sum': float(dots.sum()),
            's_matched': int(structure.sum()), 's_tight': int((structure & tight).sum())}


def _range_bins(p: np.ndarray, bin_deg: float) -> tuple[np.ndarray, np.ndarray]:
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
    bin_deg x bin_deg bin (inf where the sensor saw nothing), flattened."""
    b, r = _range_bins(points, bin_deg)
    image = np.full(int(math.ceil(360.0 / bin_deg) * math.ceil(180.0 / bin_deg)), np.inf)
    np.minimum.at(image, b, r)
    return image


def free_space_violation(src_in_tgt: np.ndarray, image: np.ndarray, bin_deg: float,
                         margin: float) -> tuple[float, int]:
    """Share of source points (already in the target frame) that lie in front of the nearest
    surface the target sensor saw in their direction (`image`: the target's range_image at
    bin_deg), by more than `margin` plus 5% of the range. Returns (share, number of source
    points in occupied bins)."""
    b_s, r_s = _range_bins(src_in_tgt, bin_deg)
    seen = image[b_s]
    occupied = np.isfinite(seen)
    tested = int(occupied.sum())
    if tested == 0:
        return 0.0, 0
    ahead = r_s[occupied] < seen[occupied] * 0.95 - margin
    return float(ahead.mean()), tested


def model_inputs(m: dict) -> np.ndarray:
    """The logistic model's inputs, in FEATURE_NAMES order, from verify()'s measurements."""
    return np.array([min(m['overlap_src'], m['overlap_tgt']), m['tight_share'],
                     m['normal_agreement'], m['free_space_violation'],
                     m['structure_tight_share']])


def confidence_from(m: dict, profile: str) -> float:
    b = COEFFICIENTS[profile]
    z = b[0] + float(np.dot(b[1:], model_inputs(m)))
    return 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, z))))


def fits_as_tightly(rival: Verification, chosen: Verification, z: float) -> bool:
    """Whether the rival pose's pairs are about as tight as the chosen pose's: its
    tight_share is not below the chosen one's by more than z standard errors of the
    difference (each share a binomial proportion over its `matched` pairs). A rival without
    measurements (pre-filtered) counts as tight: the caller judges it by confidence alone."""
    a, b = rival.measurements, chosen.measurements
    if not a or not b or not a.get('matched') or not b.get('matched'):
        return True
    gap, se = tightness_gap(a, b)
    return gap <= z * se


def tightness_gap(rival: dict, chosen: dict) -> tuple[float, float]:
    """(how far the rival's tight_share is below the chosen pose's, the standard error of
    that difference), from two measurement dicts (tight_share, matched)."""
    ta, tb = rival['tight_share'], chosen['tight_share']
    return tb - ta, math.sqrt(ta * (1 - ta) / rival['matched'] + tb * (1 - tb) / chosen['matched'])


def verify(src: CloudFeatures, tgt: CloudFeatures, T_target_source: np.ndarray,
           config: GPINetConfig) -> Verification:
    """Judge T_target_source (maps src points into tgt's frame) on the dense clouds.

    measurements: overlap_src / overlap_tgt (share of each cloud's sample with a partner within
    acceptance.overlap_radius in the other, both directions), rmse (m) of those pairs and
    rmse_ratio (rmse / radius), tight_share (share of the pairs within half the radius:
    about 1 for a correct pose, the share of volume, ~1/4, for chance partners),
    normal_agreement (mean |n_src . n_tgt| over the pairs), structure_tight_share
    (tight_share of the pairs whose point is off planes, CloudFeatures.structure: box-like
    rooms fit each other on their walls under wrong poses, their objects do not; only
    paired points pay for that test), free_space_violation (share of
    source points in the target's free space; 0 when acceptance.free_space is off),
    constraint (core/degeneracy.py, the smaller of both clouds), matched (pairs in all),
    slide_left (only for a pose under acceptance.min_constraint that passes the other tests:
    core/degeneracy.slide_test, the share of an offset along the weak motions that ICP
    leaves; the pose is degenerate when it is acceptance.max_slide or more; slide_ms its
    time, part of time_ms).
    """
    t0 = time.perf_counter()
    acc = config.acceptance
    T = np.asarray(T_target_source, dtype=np.float64)
    if not np.isfinite(T).all():
        return Verification(0.0, False, 'transform is not finite', {},
                            1e3 * (time.perf_counter() - t0))
    radius, threads = acc.overlap_radius, worker_threads(config.refine.num_threads)
    rows_s = _stride_sample(len(src.points), acc.max_verify_points)
    rows_t = _stride_sample(len(tgt.points), acc.max_verify_points)
    T_inv = invert(T)
    # np.take, not fancy indexing, for the gathers of this module: several times faster
    moved_s = transform_points(T, np.take(src.points, rows_s, axis=0))   # free space's too
    fwd = _direction(src, T, tgt, rows_s, moved_s, radius, threads)
    bwd = _direction(tgt, T_inv, src, rows_t,
                     transform_points(T_inv, np.take(tgt.points, rows_t, axis=0)), radius,
                     threads)
    matched = fwd['matched'] + bwd['matched']
    rmse = math.sqrt((fwd['sq_sum'] + bwd['sq_sum']) / matched) if matched else radius
    m = {
        'overlap_src': fwd['overlap'], 'overlap_tgt': bwd['overlap'],
        'rmse': rmse, 'rmse_ratio': rmse / radius,
        'tight_share': (fwd['tight'] + bwd['tight']) / matched if matched else 0.0,
        'normal_agreement': ((fwd['normal_sum'] + bwd['normal_sum']) / matched
                             if matched else 0.0),
        'structure_tight_share': ((fwd['s_tight'] + bwd['s_tight'])
                                  / max(1, fwd['s_matched'] + bwd['s_matched'])),
        'free_space_violation': 0.0,
        'constraint': float(min(src.constraint, tgt.constraint)),
        'matched': float(matched),
    }
    if acc.free_space:
        share, _ = free_space_violation(moved_s, tgt.range_image(acc.free_space_bin_deg),
                                        acc.free_space_bin_deg, 2.0 * radius)
        m['free_space_violation'] = share
    conf = confidence_from(m, config.profile)
    degenerate = ''
    if round(m['constraint'], 4) < acc.min_constraint:     # the reported (rounded) values
        degenerate = (f'degenerate geometry (constraint {m["constraint"]:.3f} < '
                      f'acceptance.min_constraint {acc.min_constraint}')
        rest_ok = (conf >= acc.min_confidence
                   and round(m['free_space_violation'], 4) <= acc.max_free_space)
        if acc.max_slide > 0 and config.refine.icp != 'none' and rest_ok:
            # near the gate only: does the geometry pin the pose down along its weak motions?
            shift = 2.0 / 3.0 * config.refine.max_correspondence_distance
            t_slide = time.perf_counter()
            left, which = slide_test(src, tgt, T, config, stop_at=acc.max_slide)
            m['slide_left'] = left
            m['slide_ms'] = 1e3 * (time.perf_counter() - t_slide)
            if which == 'copy':
                degenerate += ('; the source repeats the target\'s sampling, so the slide '
                               'test cannot tell')
            elif left < acc.max_slide:
                degenerate = ''
            else:
                degenerate += (f', and ICP started {shift:.2f} m off along the {which} '
                               f'does not come back: {left:.2f} of the offset left >= '
                               f'acceptance.max_slide {acc.max_slide}')
        degenerate += ': plane, line or corridor)' if degenerate else ''
    m = {k: round(float(v), 4) for k, v in m.items()}
    reasons = [degenerate] if degenerate else []
    if m['free_space_violation'] > acc.max_free_space:
        reasons.append(f'free-space violation {m["free_space_violation"]:.3f} > '
                       f'acceptance.max_free_space {acc.max_free_space} (source points where '
                       'the target sensor saw empty space)')
    if conf < acc.min_confidence:
        reasons.append(f'confidence {conf:.3f} < acceptance.min_confidence '
                       f'{acc.min_confidence} (overlap {m["overlap_src"]:.2f}/'
                       f'{m["overlap_tgt"]:.2f}, tight {m["tight_share"]:.2f}, rmse '
                       f'{m["rmse"]:.3f} m, normals {m["normal_agreement"]:.2f}, free-space '
                       f'violation {m["free_space_violation"]:.3f})')
    return Verification(round(conf, 4), not reasons, '; '.join(reasons), m,
                        1e3 * (time.perf_counter() - t0))
