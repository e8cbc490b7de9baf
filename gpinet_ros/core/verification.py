"""Verification: a registration result judged on the dense (voxelised) clouds of both sides.

FPFH inlier counts are sparse evidence: correct LiDAR poses 20 m apart carry a handful of
inliers, and a wrong pose in a repetitive scene can carry dozens. The dense clouds say more:
under a correct pose a large share of each cloud has a partner in the other at the sensor's
noise scale, the pairs sit tight (most well inside the radius), their normals agree, and no
source point lies in space the target sensor saw through (free space). Under a wrong pose the
chance partners spread out over the radius, normals disagree, and structures land in free
space. The free-space test reads the target's sensor model (core/sensor.py, measured on the raw
target): its range image in the sensor's frame at bins of twice the measured angular step,
tested only where the sensor looked, and only for a cloud seen from one viewpoint (a fused
fragment or a map has none: the test is skipped and the verification says so). What a
right pose's resampling alone puts into free space (the target's own voxelised points against
its raw range image) is subtracted, so the free-space excess means the same on a 16-beam
LiDAR, a solid-state one and a depth camera. The excess feeds the confidence like every other
measurement, and one threshold (acceptance.max_free_space) also vetoes a pose on it alone: a
source surface where the target sensor saw through empty space is a contradiction that no
right pose produces beyond resampling noise, whatever else fits, and the calibration poses
are too few to teach the logistic model that a handful of such points must outweigh a good
overlap. The measurements go into a small logistic model whose coefficients are fitted
offline on labelled pairs (`python -m benchmarks.fit_verification`, which writes
weights/verification_<profile>.json with what it was fitted on); load_model reads and checks
that file when a pipeline starts.

Everything runs on the clouds and small_gicp KD-trees that the front end already built
(CloudFeatures.icp), on a fixed-stride subsample of at most acceptance.max_verify_points
points per direction. verify reads plain parameters (VerifyParams), built from the config once
by verify_params.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from .config import GPINetConfig
from .degeneracy import slide_params, slide_test, SlideParams
from .features import CloudFeatures, range_bins, range_image
from .geometry import invert, transform_points
from .refine import worker_threads

# The logistic model: confidence = sigmoid(intercept + sum_i weights_i * x_i), x from
# model_inputs(). The measurements move together (a tight fit has agreeing normals and tight
# structure points), so single weights can come out negative with the others positive: judge
# the model by its calibration on pairs it was not fitted on
# (`python -m benchmarks.heldout_calibration`), not weight by weight.
# A source point is in the target's free space only when it lies this many overlap radii (plus
# 5% of the range) in front of the surface the target sensor saw: surface noise, the voxel grid
# and a small pose error stay within that, a wrong pose's structures do not.
FREE_SPACE_MARGIN_RADII = 2.0
# Bins of the target's range image: twice the sensor's measured angular step (one bin holds a
# few rays in both directions, so a surface seen leaves no empty bins between its rays), never
# finer than acceptance.free_space_bin_deg and never coarser than this (the ring spacing of a
# 16-beam LiDAR is 2 degrees).
FREE_SPACE_BIN_MAX_DEG = 5.0
FREE_SPACE_SELF_POINTS = 4000       # the target's own sample for its self-violation
# raw points binned into the image, a stride sample: a LiDAR or camera frame puts several rays
# into each bin of twice its angular step, and binning 75k-125k points per scan cost 5-25 ms
# (on a depth camera's odometry 42.7 -> 71.2 ms per scan); a third of them leaves each bin its
# nearest surface within the ray spacing, and the self-violation is measured on the same image
FREE_SPACE_IMAGE_POINTS = 30000
FEATURE_NAMES = ('overlap', 'tight_share', 'normal_agreement', 'free_space_excess',
                 'structure_tight_share')


@dataclass(frozen=True)
class VerificationModel:
    """The fitted logistic model of one profile (weights/verification_<profile>.json)."""

    profile: str
    intercept: float
    weights: tuple[float, ...]      # one per FEATURE_NAMES entry
    fitted_on: dict = field(default_factory=dict, compare=False)   # splits, poses, correct
    date: str = ''
    command: str = ''

    def confidence(self, m: dict) -> float:
        z = self.intercept + float(np.dot(self.weights, model_inputs(m)))
        return 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, z))))

    def to_json(self) -> str:
        return json.dumps({'profile': self.profile, 'feature_names': list(FEATURE_NAMES),
                           'intercept': self.intercept, 'weights': list(self.weights),
                           'fitted_on': self.fitted_on, 'date': self.date,
                           'command': self.command}, indent=2) + '\n'


def load_model(path: str | Path, profile: str) -> VerificationModel:
    """The model in `path`, checked: the profile asked for, FEATURE_NAMES in order, one
    finite weight per feature and a finite intercept; ValueError naming the problem."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f'{path}: cannot read the verification model ({exc.strerror})') from None
    except json.JSONDecodeError as exc:
        raise ValueError(f'{path}: not a JSON verification model ({exc})') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a JSON object')
    if data.get('profile') != profile:
        raise ValueError(f'{path}: model of profile {data.get("profile")!r}, not {profile!r}')
    if tuple(data.get('feature_names') or ()) != FEATURE_NAMES:
        raise ValueError(f'{path}: feature_names {data.get("feature_names")!r} are not '
                         f'{list(FEATURE_NAMES)} (refit with benchmarks.fit_verification)')
    weights, intercept = data.get('weights'), data.get('intercept')
    numbers = [intercept] + (list(weights) if isinstance(weights, list) else [])
    if (not isinstance(weights, list) or len(weights) != len(FEATURE_NAMES)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in numbers)):
        raise ValueError(f'{path}: intercept and {len(FEATURE_NAMES)} weights must be finite '
                         f'numbers, got {intercept!r} and {weights!r}')
    return VerificationModel(profile, float(intercept), tuple(float(v) for v in weights),
                             dict(data.get('fitted_on') or {}), str(data.get('date', '')),
                             str(data.get('command', '')))


def model_path(profile: str) -> Path:
    """The shipped model file of a profile (weights/verification_<profile>.json)."""
    from .resources import share_path

    return share_path('weights', f'verification_{profile}.json')


@lru_cache(maxsize=None)
def shipped_model(profile: str) -> VerificationModel:
    return load_model(model_path(profile), profile)


@dataclass(frozen=True)
class Verification:
    """Judgement of one pose T_target_source on the dense clouds."""

    confidence: float            # 0..1, probability that the pose is right (calibrated)
    accepted: bool               # confidence >= acceptance.min_confidence and not degenerate
    reason: str                  # '' when accepted, else why (with the numbers)
    measurements: dict = field(default_factory=dict)   # name -> float, see verify()
    time_ms: float = 0.0
    note: str = ''               # what was not measured and why ('free space not tested: ...')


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


def free_space_violation(src_in_tgt: np.ndarray, image: np.ndarray, bin_deg: float,
                         margin: float) -> tuple[float, int]:
    """Share of source points (already in the target frame) that lie in front of the nearest
    surface the target sensor saw in their direction (`image`: the target's range_image at
    bin_deg), by more than `margin` plus 5% of the range. Returns (share, number of source
    points in occupied bins)."""
    b_s, r_s = range_bins(src_in_tgt, bin_deg)
    seen = image[b_s]
    occupied = np.isfinite(seen)
    tested = int(occupied.sum())
    if tested == 0:
        return 0.0, 0
    ahead = r_s[occupied] < seen[occupied] * 0.95 - margin
    return float(ahead.mean()), tested


@dataclass(frozen=True)
class FreeSpaceView:
    """The target's side of the free-space test (free_space_view), built once per cloud."""

    why_not: str                    # '' when the test runs, else why it does not
    bin_deg: float = 0.0
    frame: np.ndarray | None = None             # the sensor model's frame (rows: its axes)
    image: np.ndarray | None = None             # range image of the raw target in `frame`
    self_violation: float = 0.0     # the target's voxelised points against that image
    sensor: object = None           # the target's SensorModel (its `looked`)

    def violation(self, src_in_tgt: np.ndarray, margin: float) -> tuple[float, int]:
        """free_space_violation of source points (in the target frame) where the target
        sensor looked, in its frame."""
        looked = src_in_tgt[self.sensor.looked(src_in_tgt)]
        if len(looked) == 0:
            return 0.0, 0
        return free_space_violation(looked @ self.frame.T, self.image, self.bin_deg, margin)


def free_space_view(tgt: CloudFeatures, finest_bin_deg: float, margin: float) -> FreeSpaceView:
    """The free-space test's view of a target cloud, kept with the cloud: its sensor model
    (CloudFeatures.sensor), range image and self-violation, or why the test cannot run (no
    viewpoint: the cloud was resampled in space, so no ray of one sensor saw its surfaces)."""
    views = tgt.__dict__.setdefault('_free_space', {})
    key = (finest_bin_deg, margin)
    if key in views:
        return views[key]
    model = tgt.sensor
    if not model.has_viewpoint:
        view = FreeSpaceView(f'free space not tested: {model.why}')
    else:
        step = max(model.azimuth_step_deg, model.elevation_step_deg)
        bin_deg = (min(FREE_SPACE_BIN_MAX_DEG, max(finest_bin_deg, 2.0 * step))
                   if math.isfinite(step) else finest_bin_deg)
        raw = tgt.points if tgt.raw is None else tgt.raw
        raw = np.take(raw, _stride_sample(len(raw), FREE_SPACE_IMAGE_POINTS), axis=0)
        image = range_image(raw @ model.frame.T, bin_deg)
        own = np.take(tgt.points, _stride_sample(len(tgt.points), FREE_SPACE_SELF_POINTS),
                      axis=0)
        view = FreeSpaceView('', bin_deg, model.frame, image, 0.0, model)
        view = replace(view, self_violation=view.violation(own, margin)[0])
    views[key] = view
    return view


def prepare_free_space(tgt: CloudFeatures, config: GPINetConfig) -> FreeSpaceView:
    """Build now the free-space view verify() reads for this target under this config (the
    odometry builds the last scan's while it waits for the next)."""
    acc = config.acceptance
    return free_space_view(tgt, acc.free_space_bin_deg,
                           FREE_SPACE_MARGIN_RADII * acc.overlap_radius)


def model_inputs(m: dict) -> np.ndarray:
    """The logistic model's inputs, in FEATURE_NAMES order, from verify()'s measurements."""
    return np.array([min(m['overlap_src'], m['overlap_tgt']), m['tight_share'],
                     m['normal_agreement'], m['free_space_excess'],
                     m['structure_tight_share']])


def fits_as_tightly(rival: Verification, chosen: Verification, z: float) -> bool:
    """Whether the rival pose's pairs are about as tight as the chosen pose's: its
    tight_share is not below the chosen one's by more than z standard errors of the
    difference (each share a binomial proportion over its `matched` pairs). A rival without
    measurements (pre-filtered) counts as tight: the caller judges it by confidence alone, as
    every rival is judged with z infinite."""
    a, b = rival.measurements, chosen.measurements
    if math.isinf(z):
        return True
    if not a or not b or not a.get('matched') or not b.get('matched'):
        return True
    gap, se = tightness_gap(a, b)
    return gap <= z * se


def tightness_gap(rival: dict, chosen: dict) -> tuple[float, float]:
    """(how far the rival's tight_share is below the chosen pose's, the standard error of
    that difference), from two measurement dicts (tight_share, matched)."""
    ta, tb = rival['tight_share'], chosen['tight_share']
    return tb - ta, math.sqrt(ta * (1 - ta) / rival['matched'] + tb * (1 - tb) / chosen['matched'])


@dataclass(frozen=True)
class VerifyParams:
    """What verify reads, from the config (verify_params)."""

    model: VerificationModel
    overlap_radius: float           # acceptance.*
    max_points: int
    free_space: bool
    free_space_bin_deg: float
    max_free_space: float
    min_confidence: float
    min_constraint: float
    max_slide: float
    slide: SlideParams | None       # None: no slide test (max_slide 0 or refine.icp 'none')
    num_threads: int                # small_gicp threads (refine.num_threads, 0 resolved)


def verify_params(config: GPINetConfig, max_points: int = 0) -> VerifyParams:
    """The config's verification parameters and the profile's shipped model (loaded and
    checked once per process); max_points > 0 replaces acceptance.max_verify_points (a
    cheaper sample, as odometry's tracking takes)."""
    acc = config.acceptance
    slide = (slide_params(config) if acc.max_slide > 0 and config.refine.icp != 'none'
             else None)
    return VerifyParams(shipped_model(config.profile), acc.overlap_radius,
                        max_points or acc.max_verify_points, acc.free_space,
                        acc.free_space_bin_deg, acc.max_free_space, acc.min_confidence,
                        acc.min_constraint, acc.max_slide, slide,
                        worker_threads(config.refine.num_threads))


def degeneracy(constraint: float, p: VerifyParams, slide: tuple[float, str] | None) -> str:
    """Why a pose is degenerate, or '': the geometry (the smaller constraint score, reported
    rounded to 4 places) is under acceptance.min_constraint and the slide test, when it ran
    (slide: its (share left, motion)), does not bring ICP back along the weak motions. A
    copy's shared sampling locks ICP, so the slide test cannot clear it."""
    if round(constraint, 4) >= p.min_constraint:
        return ''
    text = (f'degenerate geometry (constraint {constraint:.3f} < '
            f'acceptance.min_constraint {p.min_constraint}')
    if slide is not None:
        left, which = slide
        if which == 'copy':
            text += '; the source repeats the target\'s sampling, so the slide test cannot tell'
        elif left < p.max_slide:
            return ''
        else:
            text += (f', and ICP started {p.slide.shift:.2f} m off along the {which} does not '
                     f'come back: {left:.2f} of the offset left >= acceptance.max_slide '
                     f'{p.max_slide}')
    return text + ': plane, line or corridor)'


def refusals(confidence: float, m: dict, p: VerifyParams,
             degenerate: str = '') -> list[tuple[str, str]]:
    """[(rule, reason)] of a measured pose, empty when it is accepted: degenerate (the
    degeneracy text, when given), 'free space' (the free-space excess over the target's own
    resampling above acceptance.max_free_space), 'confidence' (under
    acceptance.min_confidence). m: the reported (rounded) measurements."""
    out = [('degenerate', degenerate)] if degenerate else []
    if m['free_space_excess'] > p.max_free_space:
        out.append(('free space', f'free-space excess {m["free_space_excess"]:.3f} > '
                    f'acceptance.max_free_space {p.max_free_space} (source points where '
                    'the target sensor saw empty space, beyond its own resampling: violation '
                    f'{m["free_space_violation"]:.3f})'))
    if confidence < p.min_confidence:
        out.append(('confidence', f'confidence {confidence:.3f} < acceptance.min_confidence '
                    f'{p.min_confidence} (overlap {m["overlap_src"]:.2f}/'
                    f'{m["overlap_tgt"]:.2f}, tight {m["tight_share"]:.2f}, rmse '
                    f'{m["rmse"]:.3f} m, normals {m["normal_agreement"]:.2f}, free-space '
                    f'excess {m["free_space_excess"]:.3f})'))
    return out


def _rounded(m: dict) -> dict:
    return {k: round(float(v), 4) for k, v in m.items()}


def verify(src: CloudFeatures, tgt: CloudFeatures, T_target_source: np.ndarray,
           p: VerifyParams) -> Verification:
    """Judge T_target_source (maps src points into tgt's frame) on the dense clouds.

    measurements: overlap_src / overlap_tgt (share of each cloud's sample with a partner within
    acceptance.overlap_radius in the other, both directions), rmse (m) of those pairs and
    rmse_ratio (rmse / radius), tight_share (share of the pairs within half the radius:
    about 1 for a correct pose, the share of volume, ~1/4, for chance partners),
    normal_agreement (mean |n_src . n_tgt| over the pairs), structure_tight_share
    (tight_share of the pairs whose point is off planes, CloudFeatures.structure: box-like
    rooms fit each other on their walls under wrong poses, their objects do not; only
    paired points pay for that test), free_space_violation (share of
    the source points where the target sensor looked that lie in its free space; 0 when
    acceptance.free_space is off or the target has no viewpoint), free_space_excess (that
    share less the target's self-violation, at least 0: the model's input), free_space_tested
    (1 or 0; when 0, Verification.note says why),
    constraint (core/degeneracy.py, the smaller of both clouds), matched (pairs in all),
    slide_left (only for a pose under acceptance.min_constraint that passes the other tests:
    core/degeneracy.slide_test, the share of an offset along the weak motions that ICP
    leaves; the pose is degenerate when it is acceptance.max_slide or more; slide_ms its
    time, part of time_ms).
    """
    t0 = time.perf_counter()
    T = np.asarray(T_target_source, dtype=np.float64)
    if not np.isfinite(T).all():
        return Verification(0.0, False, 'transform is not finite', {},
                            1e3 * (time.perf_counter() - t0))
    radius, threads = p.overlap_radius, p.num_threads
    rows_s = _stride_sample(len(src.points), p.max_points)
    rows_t = _stride_sample(len(tgt.points), p.max_points)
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
        'free_space_violation': 0.0, 'free_space_excess': 0.0, 'free_space_tested': 0.0,
        'constraint': float(min(src.constraint, tgt.constraint)),
        'matched': float(matched),
    }
    note = 'free space not tested: acceptance.free_space is off'
    if p.free_space:
        view = free_space_view(tgt, p.free_space_bin_deg, FREE_SPACE_MARGIN_RADII * radius)
        note = view.why_not
        if not view.why_not:
            share, _ = view.violation(moved_s, FREE_SPACE_MARGIN_RADII * radius)
            m.update(free_space_violation=share, free_space_tested=1.0,
                     free_space_excess=max(0.0, share - view.self_violation))
    conf = p.model.confidence(m)
    slide = None
    if (round(m['constraint'], 4) < p.min_constraint and p.slide is not None
            and not refusals(conf, _rounded(m), p)):
        # near the gate only: does the geometry pin the pose down along its weak motions?
        t_slide = time.perf_counter()
        slide = slide_test(src, tgt, T, p.slide, stop_at=p.max_slide)
        m['slide_left'] = slide[0]
        m['slide_ms'] = 1e3 * (time.perf_counter() - t_slide)
    degenerate = degeneracy(m['constraint'], p, slide)
    m = _rounded(m)
    reasons = refusals(conf, m, p, degenerate)
    return Verification(round(conf, 4), not reasons, '; '.join(r for _, r in reasons), m,
                        1e3 * (time.perf_counter() - t0), note)
