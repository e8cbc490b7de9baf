"""Odometry at sensor rate: track first, register globally only when tracking is not trusted.

Each scan is prepared cheaply (voxels, normals, covariances, KD-tree; no FPFH) and tracked:
constant-velocity prior -> VGICP against the local map of the last accepted scans (or the last
accepted scan alone) -> gates (ICP overlap, speed and rotation-rate bounds) -> dense
verification (core/verification.py). Only when that fails, or at the start / after a reset, or
when the stamps show a gap (dropped scans, a pause), is the global registration run (FPFH for
both scans on demand -> NSM -> ICP), and verified too; when the global step does not verify
there, tracking from the prior (identity at the start) is tried, verified like any tracked
step. A scan that verifies neither way moves nothing; the next is tried against the last
accepted scan with the global step, so a kidnap costs one scan. The pose covariance is
propagated from the Hessian of each step's ICP.

Second opinion: verification's confidence is a calibrated probability, so a tracked step under
effort.sure_confidence is wrong often enough that its own word does not publish it (a wrong
local minimum of ICP verifies at middling confidence: tracking has no rivals to be ambiguous
with, as pair mode's poses have). It is published when a second tracking from a different
start (the other prior, the other target) lands on the same pose (odometry.agree_deg /
agree_m), since ICP from two starts meeting in one minimum says the minimum does not depend on
the prior, or else when the verified global estimate, which uses no prior, agrees within
effort.distinct_deg / distinct_m. Otherwise tracking is rejected for this scan. A global step
under sure_confidence (pair mode's checks let it through) is published only when tracking
from the prior lands within effort.distinct_deg / distinct_m of it, and not at all after a
failed scan or a stamp gap, when the prior is stale.

Degenerate geometry (a corridor's axis, a wall ahead): a tracked step refused only as
degenerate keeps the constant-velocity prior along the weak motions and ICP along the others
(core/weak_motion.py); it is published when that pose verifies at effort.sure_confidence, with
the held motions named (OdometryStep.held) and a variance as large as the prior's step along
them. A scan too sparse at the configured voxel (that wall at a metre, at a scale measured on
a view down the corridor) is prepared at a finer one (_prepare).

Paths of an OdometryStep: 'origin' (first scan), 'track', 'global' (start, reset or tracking
off), 'recovered' (the global step, or tracking as a last resort, after tracking failed, a
stamp gap or a failed scan), 'failed' (nothing to publish).
"""

from __future__ import annotations

from collections import deque
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .deskew import deskew, sweep_fraction
from .features import add_fpfh, CloudFeatures, prepare_cloud
from .geometry import axis_angle_matrix, pose_errors, rotation_vector
from .pipeline import RegistrationResult, Registrator
from .refine import worker_threads

# _prepare: a scan too sparse at the config's voxel is tried at up to 2^3 = 8 x finer voxels
# (a wall at 1 m against a scale measured on a 20 m view: the ratio of the two ranges)
FINER_VOXEL_STEPS = 3


@dataclass(frozen=True)
class TrackResult:
    """One VGICP run of a scan against the previous one (small_gicp's final linearisation)."""

    transform: np.ndarray       # T_prev_curr
    hessian: np.ndarray         # (6, 6), small_gicp order (rx ry rz tx ty tz), right perturbation
    error: float                # final cost, 0.5 * sum of squared Mahalanobis residuals
    num_inliers: int
    converged: bool
    overlap: float              # num_inliers / points of the scan

    def covariance(self) -> np.ndarray:
        """(6, 6) covariance of the step, x y z rx ry rz in the current scan's frame: the
        Gauss-Newton estimate sigma^2 H^-1 with sigma^2 from the residuals (2 error / dof),
        so the arbitrary scale of the point covariances cancels."""
        return icp_covariance(self.hessian, self.error, self.num_inliers)


def icp_covariance(H: np.ndarray, error: float, num_inliers: int) -> np.ndarray:
    """sigma^2 H^-1 reordered to (x y z rx ry rz); a direction the geometry does not constrain
    (near-singular H) gets a large variance instead of an exception."""
    H = np.asarray(H, np.float64)
    sigma2 = 2.0 * max(error, 0.0) / max(num_inliers - 6, 1)
    scale = max(np.abs(np.diag(H)).max(), 1e-12)
    cov = sigma2 * np.linalg.inv(H + 1e-9 * scale * np.eye(6))
    order = [3, 4, 5, 0, 1, 2]
    cov = cov[np.ix_(order, order)]
    return 0.5 * (cov + cov.T)


def track(src: CloudFeatures, target, T_init: np.ndarray, config) -> TrackResult:
    """VGICP of src against a target scan's Gaussian voxel map (built once per scan) or
    against a small_gicp.GaussianVoxelMap given directly (the local map)."""
    import small_gicp

    ref = config.refine
    if isinstance(target, CloudFeatures):
        target = target.icp.voxel_map(ref.voxel_resolution)
    res = small_gicp.align(target, src.icp.cloud,
                           init_T_target_source=np.asarray(T_init, np.float64),
                           max_correspondence_distance=ref.max_correspondence_distance,
                           num_threads=worker_threads(ref.num_threads),
                           max_iterations=ref.max_iterations)
    T = np.asarray(res.T_target_source)
    return TrackResult(T, np.asarray(res.H), float(res.error), int(res.num_inliers),
                       bool(res.converged) and bool(np.isfinite(T).all()),
                       res.num_inliers / max(len(src.points), 1))


def _adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint of T for twists ordered (v, w): maps a right perturbation of T to the left."""
    R, t = T[:3, :3], T[:3, 3]
    skew = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    A = np.zeros((6, 6))
    A[:3, :3], A[:3, 3:], A[3:, 3:] = R, skew @ R, R
    return A


def scale_motion(T: np.ndarray, factor: float) -> np.ndarray:
    """The motion T repeated `factor` times at constant velocity (rotation about its axis,
    translation scaled; the coupling term is negligible at scan rates)."""
    w = rotation_vector(T[:3, :3])
    angle = float(np.linalg.norm(w))
    out = np.eye(4)
    if angle > 1e-9:
        out[:3, :3] = axis_angle_matrix(w / angle, factor * angle)
    out[:3, 3] = factor * T[:3, 3]
    return out


@dataclass
class OdometryStep:
    """Outcome of one scan. `pose` is the last accepted pose when `accepted` is False."""

    pose: np.ndarray                        # (4, 4) T_odom_scan
    accepted: bool                          # the pose moved with this scan (publish it)
    path: str                               # origin, track, global, recovered or failed
    message: str
    transform: np.ndarray | None = None     # T_prev_curr (prev = last accepted scan)
    dt: float | None = None                 # seconds since the last accepted scan (None: unknown)
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))  # pose, odom frame
    step_covariance: np.ndarray | None = None   # of `transform`, current scan's frame
    result: RegistrationResult | None = None    # the global registration, when one ran
    verification: object | None = None      # the Verification that decided
    confidence: float = 0.0
    num_inliers: int = 0                    # ICP inliers of the accepted step
    disagreement: tuple[float, float] | None = None   # global_every check: (deg, m)
    second_opinion: str = ''                # what confirmed an unsure tracked step: 'tracking'
    #                                         or 'global'; '' when none was needed
    held: tuple = ()                        # weak motions along which the prior was kept
    timings_ms: dict = field(default_factory=dict)


class OdometryEstimator:
    """Stream of scans -> poses; see the module docstring for the paths."""

    def __init__(self, registrator: Registrator) -> None:
        self.registrator = registrator
        self.reset()

    @property
    def config(self):
        return self.registrator.config

    def reset(self) -> None:
        self.pose = np.eye(4)
        self._previous: CloudFeatures | None = None
        self._prev_stamp: float | None = None
        self._velocity: tuple[np.ndarray, float] | None = None  # (plausible motion, its dt)
        self._cov = np.zeros((6, 6))            # pose covariance, right perturbation (v, w)
        self._failures = 0                      # scans failed since the last accepted one
        self._tracked = 0                       # tracked scans since the last global step
        self._described: CloudFeatures | None = None   # the current scan with FPFH, if computed
        self._map = None                        # local map (odom frame) of the last scans
        self._map_scans = 0                     # scans inserted into it
        self._spacings: deque = deque(maxlen=20)  # stamp spacing of the last accepted steps
        self._sensor = None                     # the stream's sensor model, once measured

    # --- public ---------------------------------------------------------------------------------
    def update(self, points: np.ndarray, stamp: float | None = None,
               times: np.ndarray | None = None) -> OdometryStep:
        """Add a scan (stamp in seconds, per-point times for deskewing, both optional).
        ValueError for an unusable cloud or a stamp not after the last accepted one."""
        odo = self.config.odometry
        t_start = time.perf_counter()
        dt = None
        if stamp is not None and self._prev_stamp is not None:
            dt = float(stamp - self._prev_stamp)
            if dt <= 0:
                raise ValueError(f'scan stamp {stamp:.6f} s is not after the last accepted '
                                 f'scan ({self._prev_stamp:.6f} s)')
        timings: dict = {}
        if odo.deskew and self._velocity is not None:
            t0 = time.perf_counter()
            sweep = self._predict(odo.scan_period)
            points = deskew(points, sweep_fraction(times, np.asarray(points)), sweep)
            timings['deskew'] = 1e3 * (time.perf_counter() - t0)
        current = self._prepare(points)
        if self._sensor is not None:            # one sensor per stream: measured once (10-16 ms)
            current.__dict__['sensor'] = self._sensor
        timings.update(current.timings_ms)
        if self._previous is None:
            if self.config.acceptance.free_space:   # the stream's sensor model, first scan
                self._sensor = current.sensor
            self._previous, self._prev_stamp = current, stamp
            self._insert(current)
            return self._step(True, 'origin', 'first scan: odometry origin', timings, t_start)
        prior = self._predict(dt if dt is not None else odo.scan_period)
        why_global = self._why_global(dt)
        track_why = ''
        glob = None                             # the global step, once run for this scan
        if not why_global:
            outcome = self._try_track(current, prior, dt, timings, fresh=True)
            if outcome.accepted:
                outcome, glob = self._second_opinion(current, outcome, prior, timings, glob)
            if outcome.accepted:
                self._tracked += 1
                if odo.global_every and self._tracked % odo.global_every == 0:
                    outcome.disagreement = self._global_check(current, outcome, timings)
                return self._commit(current, stamp, outcome, timings, t_start)
            track_why = outcome.message
        outcome = glob if glob is not None else self._try_global(current, timings)
        if outcome.accepted:
            fresh = not self._failures and not self._gap(dt)
            outcome = self._confirm_global(current, outcome, prior if fresh else None, timings)
        if outcome.accepted:
            # 'global' only where no tracking could be expected (start, reset, tracking off)
            start = self._velocity is None or not odo.track
            outcome.path = 'global' if start else 'recovered'
            why = f'tracking rejected: {track_why}' if track_why else why_global
            outcome.message = f'{outcome.path} ({why}): {outcome.message}'
            self._tracked = 0
            return self._commit(current, stamp, outcome, timings, t_start)
        if why_global and odo.track and not track_why:
            # the global step failed at the start, after a gap or a failure: the prior
            # (identity at the start) may still hold; the tracked pose must verify all the same
            fallback = self._try_track(current, prior, dt, timings)
            if fallback.accepted:
                fallback, _ = self._second_opinion(current, fallback, prior, timings, outcome)
            if fallback.accepted:
                fallback.path = 'track' if self._velocity is None else 'recovered'
                fallback.message = f'{fallback.path} by tracking from the prior ' \
                                   f'({why_global}; global: {outcome.message}): ' \
                                   f'{fallback.message}'
                return self._commit(current, stamp, fallback, timings, t_start)
            track_why = fallback.message
        self._failures += 1
        why = '; '.join(x for x in (f'tracking: {track_why}' if track_why else why_global,
                                    f'global: {outcome.message}') if x)
        self._described = None
        return self._step(False, 'failed', f'scan not registered, nothing published ({why}); '
                          'the next scan is tried against the last accepted one', timings,
                          t_start, result=outcome.result, verification=outcome.verification)

    def _prepare(self, points: np.ndarray) -> CloudFeatures:
        """prepare_cloud at the config's voxel, or, when that leaves fewer than
        preprocess.min_points voxels of a scan that has enough points (a wall a metre ahead
        of a hand-held sensor, at the scale measured on a view down a corridor), at the
        largest finer voxel (halved, at most FINER_VOXEL_STEPS times) that keeps them: the
        points are there, the grid was chosen on other scans. Tracking's map and distances
        keep their scale; verification decides as for any scan. ValueError otherwise."""
        from .preprocess import valid_points, voxel_downsample

        try:
            return prepare_cloud(points, self.config)
        except ValueError:
            pre = self.config.preprocess
            xyz = valid_points(points, pre.min_range, pre.max_range)
            if len(xyz) < pre.min_points or len(xyz) > pre.max_points:
                raise
            for k in range(1, FINER_VOXEL_STEPS + 1):
                voxel = pre.voxel_size / 2 ** k
                if len(voxel_downsample(xyz, voxel)) >= pre.min_points:
                    finer = dataclasses.replace(self.config, preprocess=dataclasses.replace(
                        pre, voxel_size=voxel))
                    return prepare_cloud(points, finer)
            raise

    def prepare_next(self) -> float:
        """Build now what tracking the next scan reads from the last accepted one (its VGICP
        voxel map, its free-space view: sensor model and range image), which update()
        otherwise builds on first use; returns the milliseconds spent. The node calls it after
        publishing a pose, so that this work is off the next scan's latency (the per-scan
        cost is the same)."""
        prev = self._previous
        if prev is None:
            return 0.0
        t0 = time.perf_counter()
        cfg = self.config
        if self._map is None and cfg.odometry.track:
            prev.icp.voxel_map(cfg.refine.voxel_resolution)
        if cfg.acceptance.free_space:
            from .verification import prepare_free_space

            prepare_free_space(prev, cfg)
        return 1e3 * (time.perf_counter() - t0)

    # --- decisions ------------------------------------------------------------------------------
    def _why_global(self, dt: float | None) -> str:
        """'' when tracking may be tried, else why the global step runs first."""
        odo = self.config.odometry
        if not odo.track:
            return 'tracking off'
        if self._failures:
            return f'{self._failures} scan(s) failed since the last accepted one'
        if self._velocity is None and odo.constant_velocity:
            return 'no motion estimate yet (start or reset)'
        if self._gap(dt):
            return (f'stamp gap {dt:.3f} s > odometry.max_gap_periods {odo.max_gap_periods:g} '
                    f'x the {self._period():.3f} s scan spacing')
        return ''

    def _gap(self, dt: float | None) -> bool:
        k = self.config.odometry.max_gap_periods
        return dt is not None and k > 0 and dt > k * self._period()

    def _period(self) -> float:
        """The spacing of the scans this estimator gets: the median of the last accepted
        steps (one drop or pause does not move it; a consumer that keeps only the newest scan
        while busy gets them further apart, and that is its normal spacing, not a gap);
        odometry.scan_period before any is known. A gap is a stamp spacing that the
        constant-velocity prior was not measured over; the first motion was measured over
        the first spacing, so until a second is known that spacing is the period (a 2 Hz
        sensor's 0.5 s is its rate, and a prior measured over a hidden drop spans it too)."""
        seen = list(self._spacings)
        if not seen:
            return self.config.odometry.scan_period
        return float(np.median(seen))

    def _implausible(self, T: np.ndarray, dt: float | None) -> str:
        odo = self.config.odometry
        dt = dt if dt is not None else odo.scan_period
        rot_deg, trans_m = pose_errors(T, np.eye(4))
        speed, rate = trans_m / dt, rot_deg / dt
        if speed > odo.max_speed:
            return f'speed {speed:.1f} m/s > odometry.max_speed {odo.max_speed:g}'
        if rate > odo.max_rotation_rate:
            return (f'rotation rate {rate:.0f} deg/s > odometry.max_rotation_rate '
                    f'{odo.max_rotation_rate:g}')
        return ''

    def _predict(self, dt: float) -> np.ndarray:
        """Constant-velocity prediction of T_prev_curr over dt (identity without a motion)."""
        if self._velocity is None or not self.config.odometry.constant_velocity:
            return np.eye(4)
        T, dt_v = self._velocity
        return scale_motion(T, dt / dt_v)

    # --- the two paths --------------------------------------------------------------------------
    def _icp(self, current: CloudFeatures, prior: np.ndarray, timings: dict) -> TrackResult:
        """VGICP from the prior against the local map (or the last accepted scan); the
        transform is T_prev_curr either way."""
        cfg = self.config
        t0 = time.perf_counter()
        if self._map is not None:               # against the last scans, in the odom frame
            tr = track(current, self._map, self.pose @ prior, cfg)
            tr = dataclasses.replace(tr, transform=np.linalg.inv(self.pose) @ tr.transform)
        else:
            tr = track(current, self._previous, prior, cfg)
        timings['track_icp'] = timings.get('track_icp', 0.0) + 1e3 * (time.perf_counter() - t0)
        return tr

    def _confirm_global(self, current: CloudFeatures, glob: OdometryStep,
                        prior: np.ndarray | None, timings: dict) -> OdometryStep:
        """A verified global step under effort.sure_confidence needs a second opinion too:
        tracking from the prior (which the global step does not use) must land within
        effort.distinct_deg / distinct_m of it. A stale prior (None: after a failed scan or a
        stamp gap) gives none: an unsure global pose near it may be wrong in the same way
        (scans from opposite sides of a symmetric room both read as no motion). A sure one,
        or one with tracking off, stands."""
        eff = self.config.effort
        if glob.confidence >= eff.sure_confidence or not self.config.odometry.track:
            return glob
        unsure = (f'unsure global pose (confidence {glob.confidence:.2f} < '
                  f'effort.sure_confidence {eff.sure_confidence:g})')
        if prior is None:
            return OdometryStep(self.pose, False, 'global',
                                f'{unsure} without a second opinion: the prior is stale (a '
                                'failed scan or a stamp gap since the last accepted one)',
                                result=glob.result, verification=glob.verification)
        tr = self._icp(current, prior, timings)
        d = pose_errors(tr.transform, glob.transform) if np.isfinite(tr.transform).all() \
            else (float('inf'), float('inf'))
        if d[0] <= eff.distinct_deg and d[1] <= eff.distinct_m:
            glob.second_opinion = 'tracking'
            glob.message += (f'; {unsure}: tracking from the prior agrees ({d[0]:.2f} deg / '
                             f'{d[1]:.3f} m)')
            return glob
        return OdometryStep(self.pose, False, 'global',
                            f'{unsure} without a second opinion: tracking from the prior '
                            f'lands {d[0]:.2f} deg / {d[1]:.3f} m away', result=glob.result,
                            verification=glob.verification)

    def _try_track(self, current: CloudFeatures, prior: np.ndarray, dt: float | None,
                   timings: dict, fresh: bool = False) -> OdometryStep:
        """VGICP from the prior, gated and verified; `fresh`: the prior is a motion measured
        on the last scans (no start, gap or failure since), which may then hold the motions
        the geometry leaves free (_hold_weak)."""
        odo = self.config.odometry
        tr = self._icp(current, prior, timings)
        fail = ''
        if not np.isfinite(tr.transform).all():
            fail = 'ICP diverged (non-finite pose)'
        elif tr.overlap < odo.min_track_overlap:
            fail = (f'ICP matched {tr.overlap:.2f} of the scan < odometry.min_track_overlap '
                    f'{odo.min_track_overlap:g}')
        else:
            fail = self._implausible(tr.transform, dt)
        if fail:
            return OdometryStep(self.pose, False, 'track', fail)
        ver = self._verify(current, tr.transform, timings, 'track_verify', odo.verify_points)
        if not ver.accepted:
            held = self._hold_weak(current, tr, prior, dt, ver, timings) if fresh else None
            return held or OdometryStep(self.pose, False, 'track',
                                        f'verification: {ver.reason}', verification=ver)
        # ICP out of iterations before its convergence test is no failure by itself: the pose
        # it reached verifies or not like any other
        note = '' if tr.converged else ', ICP at its iteration limit'
        return OdometryStep(self.pose, True, 'track',
                            f'tracked (ICP overlap {tr.overlap:.2f}, confidence '
                            f'{ver.confidence:.2f}{note})', transform=tr.transform, dt=dt,
                            step_covariance=tr.covariance(), verification=ver,
                            confidence=ver.confidence, num_inliers=tr.num_inliers)

    def _hold_weak(self, current: CloudFeatures, tr: TrackResult, prior: np.ndarray,
                   dt: float | None, ver, timings: dict) -> OdometryStep | None:
        """A tracked step refused only as degenerate, solved on the motions the geometry
        constrains with the constant-velocity prior kept along the weak ones
        (core/weak_motion.py); published when that pose verifies at effort.sure_confidence
        on everything but the degeneracy it was refused for, with a variance along the held
        motions as large as the prior's step. None when it does not apply or verify."""
        from .verification import refusals, verify, verify_params
        from .weak_motion import held_covariance, hold_prior, prior_sigma, weak_twists

        cfg = self.config
        odo, sure = cfg.odometry, cfg.effort.sure_confidence
        if not (odo.hold_weak_motions and odo.constant_velocity and self._velocity is not None):
            return None
        p = verify_params(cfg, max_points=odo.verify_points)
        if not ver.reason.startswith('degenerate geometry') or \
                refusals(ver.confidence, ver.measurements, p):
            return None                         # refused for more than its degeneracy
        weak = weak_twists(current, self._previous, tr.transform, cfg.acceptance.min_constraint,
                           tr.hessian)
        if not weak:
            return None
        twists = [w for _, w in weak]
        T = hold_prior(tr.transform, prior, twists, current.points)
        if self._implausible(T, dt):
            return None
        # the slide test already said the weak motions are free: not run again
        held = verify(current, self._previous, T, dataclasses.replace(p, slide=None))
        timings['track_verify'] = timings.get('track_verify', 0.0) + held.time_ms
        if held.confidence < sure or refusals(held.confidence, held.measurements, p):
            return None
        sigma = prior_sigma(prior, current.points, cfg.refine.max_correspondence_distance)
        what = tuple(w for w, _ in weak)
        return OdometryStep(self.pose, True, 'track',
                            f'tracked on the constrained motions (confidence '
                            f'{held.confidence:.2f}); {ver.reason}: the constant-velocity '
                            f'prior holds along the {", ".join(what)} (sigma {sigma:.2f} m)',
                            transform=T, dt=dt,
                            step_covariance=held_covariance(tr.hessian, tr.error,
                                                            tr.num_inliers, twists,
                                                            current.points, sigma),
                            verification=held, confidence=held.confidence,
                            num_inliers=tr.num_inliers, held=what)

    def _second_opinion(self, current: CloudFeatures, step: OdometryStep, prior: np.ndarray,
                        timings: dict, glob: OdometryStep | None
                        ) -> tuple[OdometryStep, OdometryStep | None]:
        """An accepted tracked step under effort.sure_confidence, confirmed (by a second
        tracking, else by the global estimate) or turned into a rejection; also returns the
        global step when one ran (or was given: `glob`), so that it is not run twice."""
        cfg = self.config
        eff, odo = cfg.effort, cfg.odometry
        if step.confidence >= eff.sure_confidence:
            return step, glob
        unsure = (f'unsure (confidence {step.confidence:.2f} < effort.sure_confidence '
                  f'{eff.sure_confidence:g})')
        again = self._second_track(current, prior, timings)
        if again is None:
            tracking = 'no second tracking (no other target or prior)'
        else:
            d = pose_errors(again, step.transform)
            if d[0] <= odo.agree_deg and d[1] <= odo.agree_m:
                step.second_opinion = 'tracking'
                step.message += (f'; {unsure}: a second tracking agrees ({d[0]:.2f} deg / '
                                 f'{d[1]:.3f} m)')
                return step, glob
            tracking = (f'a second tracking lands {d[0]:.2f} deg / {d[1]:.3f} m away '
                        f'(> odometry.agree_deg {odo.agree_deg:g} / agree_m {odo.agree_m:g})')
        if glob is None:
            glob = self._try_global(current, timings)
        if glob.accepted:
            d = pose_errors(glob.transform, step.transform)
            if d[0] <= eff.distinct_deg and d[1] <= eff.distinct_m:
                step.second_opinion = 'global'
                step.message += (f'; {unsure}: the global estimate agrees ({d[0]:.2f} deg / '
                                 f'{d[1]:.3f} m)')
                return step, glob
            why = f'the verified global estimate is {d[0]:.2f} deg / {d[1]:.3f} m away'
        else:
            why = f'the global step did not verify ({glob.message})'
        return OdometryStep(self.pose, False, step.path,
                            f'tracked step {unsure} without a second opinion: {tracking}; '
                            f'{why}', verification=step.verification), glob

    def _second_track(self, current: CloudFeatures, prior: np.ndarray,
                      timings: dict) -> np.ndarray | None:
        """T_prev_curr tracked again from a different start: against the last accepted scan
        when the local map (of more than that scan) served the first tracking (else the same
        scan), from the identity
        when the prior was a motion (else the prior); None when nothing would differ or ICP
        did not converge."""
        moved = max(pose_errors(prior, np.eye(4))) > 1e-9
        other_target = self._map is not None and self._map_scans > 1   # not the last scan
        if not (moved or other_target):
            return None
        t0 = time.perf_counter()
        tr = track(current, self._previous, np.eye(4) if moved else prior, self.config)
        timings['second_track'] = timings.get('second_track', 0.0) + \
            1e3 * (time.perf_counter() - t0)
        return tr.transform if tr.converged else None

    def _try_global(self, current: CloudFeatures, timings: dict) -> OdometryStep:
        """FPFH on demand for both scans (the previous one keeps its descriptors), then the
        global registration, which verifies its own pose (pipeline.Registrator)."""
        cfg = self.config
        src = add_fpfh(current, cfg)
        reused = self._previous.described
        tgt = add_fpfh(self._previous, cfg)
        self._previous = tgt
        timings['src_fpfh'] = src.timings_ms['fpfh']
        if not reused:
            timings['tgt_fpfh'] = tgt.timings_ms['fpfh']
        result = self.registrator.register_features(src, tgt, None, reused_target=True)
        for key, value in result.timings_ms.items():    # the pipeline's own stages
            if not key.startswith(('src_', 'tgt_')) and key != 'total':
                timings[f'global_{key}'] = value
        self._described = src
        ver = result.verification                       # the pipeline verifies its pose
        if not result.success or ver is None:
            return OdometryStep(self.pose, False, 'global', result.message, result=result,
                                verification=ver)
        # one more VGICP from the verified pose: its Hessian gives the step's covariance
        t0 = time.perf_counter()
        tr = track(src, tgt, result.transform, cfg)
        timings['global_covariance'] = 1e3 * (time.perf_counter() - t0)
        return OdometryStep(self.pose, True, 'global', f'{result.message}, confidence '
                            f'{ver.confidence:.2f}', transform=result.transform,
                            step_covariance=tr.covariance(), result=result, verification=ver,
                            confidence=ver.confidence, num_inliers=tr.num_inliers)

    def _global_check(self, current: CloudFeatures, tracked: OdometryStep,
                      timings: dict) -> tuple[float, float] | None:
        """global_every: the global estimate beside the tracked one, (deg, m) apart, or None
        when the global step did not verify."""
        glob = self._try_global(current, timings)
        if not glob.accepted:
            tracked.message += f'; global check not verified ({glob.message})'
            return None
        d = pose_errors(glob.transform, tracked.transform)
        tracked.message += f'; global check: {d[0]:.3f} deg / {d[1]:.3f} m from tracking'
        return d

    def _verify(self, src: CloudFeatures, T: np.ndarray, timings: dict, key: str,
                points: int = 0):
        from .verification import verify, verify_params

        # points: a cheaper sample for the tracked scans
        ver = verify(src, self._previous, T, verify_params(self.config, max_points=points))
        timings[key] = timings.get(key, 0.0) + ver.time_ms
        return ver

    # --- bookkeeping ----------------------------------------------------------------------------
    def _commit(self, current: CloudFeatures, stamp: float | None, step: OdometryStep,
                timings: dict, t_start: float) -> OdometryStep:
        S = step.transform
        dt = step.dt if step.dt is not None else (
            stamp - self._prev_stamp if stamp is not None and self._prev_stamp is not None
            else None)
        if not self._implausible(S, dt):        # a kidnap's jump is no velocity
            self._velocity = (S, dt if dt is not None else self.config.odometry.scan_period)
        A = _adjoint(np.linalg.inv(S))
        self._cov = A @ self._cov @ A.T + step.step_covariance
        self.pose = self.pose @ S
        self._insert(current)
        described = self._described             # keep descriptors paid for this scan
        self._previous = described if described is not None and described.icp is current.icp \
            else current
        self._described = None
        self._prev_stamp = stamp
        if dt is not None:
            self._spacings.append(dt)
        self._failures = 0
        step.pose, step.dt = self.pose.copy(), dt
        step.covariance = self.covariance()
        step.timings_ms = dict(timings, total=1e3 * (time.perf_counter() - t_start))
        return step

    def _insert(self, scan: CloudFeatures) -> None:
        """Add an accepted scan to the local map (odometry.local_map_scans > 0): VGICP voxels
        of the refine resolution, those unseen for that many scans dropped (LRU)."""
        import small_gicp

        n = self.config.odometry.local_map_scans
        if n <= 0:
            return
        if self._map is None:
            self._map = small_gicp.GaussianVoxelMap(self.config.refine.voxel_resolution)
            self._map.set_lru(n, 1)
        self._map.insert(scan.icp.cloud, self.pose)
        self._map_scans += 1

    def covariance(self) -> np.ndarray:
        """(6, 6) pose covariance, x y z rx ry rz about the odom frame's axes (nav_msgs)."""
        R = np.kron(np.eye(2), self.pose[:3, :3])
        return R @ self._cov @ R.T

    def _step(self, accepted: bool, path: str, message: str, timings: dict, t_start: float,
              **kw) -> OdometryStep:
        return OdometryStep(self.pose.copy(), accepted, path, message,
                            covariance=self.covariance(),
                            timings_ms=dict(timings, total=1e3 * (time.perf_counter() - t_start)),
                            **kw)
