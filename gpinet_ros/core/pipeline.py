"""Registration pipeline: FPFH front end -> inlier scores -> NSM pose -> ICP -> verification.

`Registrator` handles one pair; a stream of scans is core/odometry.py's `OdometryEstimator`
(tracking first, this pipeline when tracking cannot be trusted).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from .config import GPINetConfig, NSMConfig
from .correspondences import correspondence_xyz, match_features
from .features import CloudFeatures, compute_features, with_keypoints
from .geometry import inlier_labels, pose_errors, pose_errors_many
from .nsm import (pairwise_distance, refine_pose, select_seeds, spatial_compatibility,
                  spectral_scores, two_stage_nsm)
from .refine import beyond_correction, icp_align
from .resources import share_path
from .verification import Verification, fits_as_tightly, verify


class InlierScorer(Protocol):
    """The slot GPI-Net plugs into: per-correspondence scores (and features) for the NSM."""

    def score(self, corr: Tensor, m_sc: Tensor | None = None,
              sigma_d: float | None = None) -> tuple[Tensor, Tensor | None, float]:
        """corr (1, N, 6) -> (scores (1, N), L2-normalised feats (1, N, C) or None, sigma).

        m_sc: corr's spatial compatibility at sigma_d, offered for reuse (N x N is costly)."""


@dataclass(frozen=True)
class PoseEstimate:
    transform: np.ndarray       # (4, 4) float64 T_target_source, best hypothesis after IRLS
    inlier_mask: np.ndarray     # (K,) bool
    agreement: float
    hypotheses: np.ndarray      # (S, 4, 4) float64 T_target_source, one per seed, unrefined
    support: np.ndarray         # (S,) int64 inlier correspondences of each hypothesis


@dataclass(frozen=True)
class Hypothesis:
    """A refined and verified pose (RegistrationResult.alternatives)."""

    transform: np.ndarray       # (4, 4) T_target_source
    num_inliers: int            # correspondences under nsm.inlier_threshold
    verification: Verification


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of one registration; `transform` maps source points into the target frame.

    `success` is the verification's decision (core/verification.py) after the inlier
    pre-filters; `verification` holds its confidence and measurements.
    """

    transform: np.ndarray           # (4, 4) float64 T_target_source
    success: bool
    message: str
    correspondences: np.ndarray     # (K, 6) float32 [src xyz | tgt xyz], keypoints of each cloud
    inlier_mask: np.ndarray         # (K,) bool under the final transform
    agreement: float                # share of strong hypotheses that agree with the chosen one
    constraint: float               # 0..1, how well both clouds' geometry fixes all 6 DoF
    method: str
    timings_ms: dict = field(default_factory=dict)
    verification: Verification | None = None    # None when no pose was estimated
    # Ambiguity: 1 - support of the best hypothesis of another mode (further from the chosen
    # pose than effort.distinct_deg / distinct_m, and resting mostly on other correspondences:
    # pipeline.same_mode) / the best support (the chosen one's unless a runner-up was
    # promoted). Near 0: repetitive or symmetric scene, another pose is about as well
    # supported.
    score_gap: float = 1.0
    # Chosen confidence minus the best distinct rival's, when rivals were verified (None not).
    confidence_gap: float | None = None
    # The effort.top_k best distinct accepted hypotheses, best first (the chosen one first
    # when it was accepted); empty when top_k is 1.
    alternatives: tuple[Hypothesis, ...] = ()
    attempts: tuple[str, ...] = ()  # attempts that ran: 'first', 'rivals', 'mutual', ...

    @property
    def num_correspondences(self) -> int:
        return len(self.correspondences)

    @property
    def num_inliers(self) -> int:
        return int(self.inlier_mask.sum())

    @property
    def inlier_ratio(self) -> float:
        return self.num_inliers / max(1, self.num_correspondences)

    @property
    def confidence_score(self) -> float:
        """The verification's calibrated confidence (0 when nothing was verified)."""
        return self.verification.confidence if self.verification is not None else 0.0

    def confidence(self) -> dict:
        """Flat summary for diagnostics: pre-filter numbers, the verification's confidence
        and every measurement (prefixed verify_), ambiguity, attempts."""
        out = {'num_inliers': self.num_inliers, 'inlier_ratio': round(self.inlier_ratio, 4),
               'agreement': round(self.agreement, 4), 'constraint': round(self.constraint, 4),
               'confidence': round(self.confidence_score, 4),
               'score_gap': round(self.score_gap, 4), 'attempts': ','.join(self.attempts)}
        if self.confidence_gap is not None:
            out['confidence_gap'] = round(self.confidence_gap, 4)
        if self.verification is not None:
            out.update({f'verify_{k}': v for k, v in self.verification.measurements.items()})
            out['verify_ms'] = round(self.verification.time_ms, 2)
            if self.verification.reason:
                out['verify_reason'] = self.verification.reason
        return out

    def errors(self, T_gt: np.ndarray) -> tuple[float, float]:
        """(RE degrees, TE metres) against a reference transform."""
        return pose_errors(self.transform, T_gt)


def estimate_pose(corr: np.ndarray, nsm: NSMConfig, scorer: InlierScorer | None = None,
                  device: str = 'cpu') -> PoseEstimate:
    """Seeds (NMS) -> two-stage NSM -> best hypothesis by inlier count -> IRLS refinement.

    With scorer None the seeds come from spectral scores of the spatial compatibility graph
    (network-free); with GPI-Net they come from its logits and the consensus sets from its
    learned features. Every seed's hypothesis is returned too (ambiguity, top-k, rivals).
    """
    with torch.inference_mode():
        c = torch.as_tensor(np.ascontiguousarray(corr), dtype=torch.float32,
                            device=device).unsqueeze(0)                     # (1, K, 6)
        src, tgt = c[..., :3], c[..., 3:]
        d_src = pairwise_distance(src)                                      # (1, K, K)
        M_sc = spatial_compatibility(src, tgt, nsm.sigma_d, d_src)
        feats, feat_sigma = None, 1.0
        if scorer is None:
            scores = spectral_scores(M_sc, nsm.power_iterations)
        else:
            scores, feats, feat_sigma = scorer.score(c, M_sc, nsm.sigma_d)
        seeds = select_seeds(scores, src, nsm.inlier_threshold, nsm.seed_ratio, nsm.max_seeds,
                             d_src=d_src)
        del d_src
        out = two_stage_nsm(src, tgt, scores, seeds, feats, feat_sigma, nsm.k1, nsm.k2,
                            nsm.inlier_threshold, nsm.sigma_d, nsm.power_iterations, M_sc)
        T, mask = refine_pose(src, tgt, out.transform, nsm.inlier_threshold,
                              nsm.refine_iterations)
    return PoseEstimate(T[0].double().cpu().numpy(), mask[0].cpu().numpy(),
                        float(out.agreement[0]), out.hypotheses[0].double().cpu().numpy(),
                        out.num_inliers[0].cpu().numpy().astype(np.int64))


def refine_hypothesis(corr: np.ndarray, T: np.ndarray, nsm: NSMConfig) -> np.ndarray:
    """IRLS refinement (nsm.refine_pose) of one hypothesis on the correspondences."""
    with torch.inference_mode():
        c = torch.as_tensor(np.ascontiguousarray(corr), dtype=torch.float32).unsqueeze(0)
        T0 = torch.as_tensor(T, dtype=torch.float32).unsqueeze(0)
        T1, _ = refine_pose(c[..., :3], c[..., 3:], T0, nsm.inlier_threshold,
                            nsm.refine_iterations)
    return T1[0].double().numpy()


def distinct(T_a: np.ndarray, T_b: np.ndarray, max_deg: float, max_m: float) -> bool:
    """Poses further apart than the success thresholds (either error)."""
    d_rot, d_trans = pose_errors(T_a, T_b)
    return d_rot > max_deg or d_trans > max_m


def distinct_mask(hyps: np.ndarray, T: np.ndarray, max_deg: float, max_m: float) -> np.ndarray:
    """(H,) bool: which of (H, 4, 4) poses are `distinct` from T, in one vectorised pass (a
    non-finite pose counts as distinct, as pose_errors makes it infinitely far)."""
    d_rot, d_trans = pose_errors_many(hyps, T)
    with np.errstate(invalid='ignore'):
        return ~((d_rot <= max_deg) & (d_trans <= max_m))


def distinct_order(hyps: np.ndarray, support: np.ndarray, max_deg: float,
                   max_m: float) -> list[int]:
    """Hypothesis indices by support, keeping only those distinct from every kept one."""
    kept: list[int] = []
    free = np.ones(len(hyps), bool)             # not near any kept hypothesis yet
    for i in np.argsort(-support, kind='stable'):
        if support[i] <= 0:
            break
        if free[i]:
            kept.append(int(i))
            free &= distinct_mask(hyps, hyps[i], max_deg, max_m)
    return kept


def same_mode(corr: np.ndarray, T: np.ndarray, chosen_mask: np.ndarray, threshold: float,
              share: float) -> bool:
    """Whether at least `share` of hypothesis T's inliers are inliers of the chosen pose too:
    the same solution reached from another seed, a few degrees or decimetres off, which ICP
    brings back (room/748's best distinct one, 8 deg off, shares 42 of its 57). A rival of a
    symmetric scene rests on other correspondences (room/748's true pose: 3 of 33).
    share 0: never."""
    mine = inlier_labels(corr, T, threshold)
    n = int(mine.sum())
    return share > 0 and n > 0 and int((mine & chosen_mask).sum()) >= share * n


def score_gap(est: PoseEstimate, corr: np.ndarray, T: np.ndarray, chosen_mask: np.ndarray,
              effort, threshold: float) -> float:
    """1 - support of the best hypothesis of another mode (distinct from T, further than
    effort.distinct_deg / distinct_m, and not same_mode) / the best support: near 0 when
    another pose is about as well supported by other correspondences."""
    apart = (est.support > 0) & distinct_mask(est.hypotheses, T, effort.distinct_deg,
                                              effort.distinct_m)
    top = max(int(est.support.max()), 1)
    for i in np.flatnonzero(apart)[np.argsort(-est.support[apart], kind='stable')]:
        if not same_mode(corr, est.hypotheses[i], chosen_mask, threshold,
                         effort.same_mode_share):
            return 1.0 - float(est.support[i]) / top
    return 1.0


def load_scorer(config: GPINetConfig) -> InlierScorer | None:
    """The configured scorer: None for 'nsm', the GPI-Net weights for 'gpinet'.

    Unusable weights raise ValueError, or fall back to the network-free path when
    estimator.fallback_to_nsm is set (the caller reports `Registrator.fallback_reason`).
    """
    if config.estimator.method == 'nsm':
        return None
    from .model.weights import load_weights

    path = config.estimator.weights or str(share_path('weights', f'gpinet_{config.profile}.pt'))
    model = load_weights(path, device=config.estimator.device, config=config)
    return model.eval()


@dataclass
class _Candidate:
    """One pose on its way to a result: refined, pre-filtered, verified."""

    transform: np.ndarray           # (4, 4) T_target_source
    corr: np.ndarray
    mask: np.ndarray
    agreement: float
    note: str       # 'icp', 'icp rejected', 'no icp', 'prior+icp', 'icp beyond max_correction'
    verification: Verification
    prefilter: str                  # '' or why the inlier pre-filters failed
    origin: str = ''                # where a rival came from, when not the runner-ups
    # inliers of the pose or of the estimate ICP refined into it: the correspondences its mode
    # rests on (same_mode), as ICP can move a LiDAR estimate beyond the inlier threshold
    mode_mask: np.ndarray | None = None

    @property
    def mode(self) -> np.ndarray:
        return self.mask if self.mode_mask is None else self.mode_mask

    @property
    def accepted(self) -> bool:
        return not self.prefilter and self.verification.accepted


@dataclass
class _Attempt:
    name: str
    src: CloudFeatures
    tgt: CloudFeatures
    corr: np.ndarray
    estimate: PoseEstimate | None
    chosen: _Candidate | None       # None: too few correspondences for an estimate
    why: str = ''


class Registrator:
    """Registers one source cloud to one target cloud with a fixed config."""

    def __init__(self, config: GPINetConfig, scorer: InlierScorer | None = None) -> None:
        self.config = config.validate()
        self.fallback_reason = ''
        if config.estimator.num_threads > 0:
            torch.set_num_threads(config.estimator.num_threads)
        if scorer is None and config.estimator.method != 'nsm':
            try:
                scorer = load_scorer(config)
            except ValueError as exc:
                if not config.estimator.fallback_to_nsm:
                    raise
                self.fallback_reason = f'GPI-Net weights unusable, running network-free: {exc}'
        self.scorer = scorer
        self.method = 'gpinet' if scorer is not None else 'nsm'
        self._other: tuple[bool, InlierScorer | None] | None = None   # loaded on first use

    # --- public interface ---------------------------------------------------------------------
    def features(self, points: np.ndarray) -> CloudFeatures:
        """Front end for one cloud (raises ValueError on unusable input)."""
        return compute_features(points, self.config)

    def register(self, src_points: np.ndarray, tgt_points: np.ndarray) -> RegistrationResult:
        """Register raw (N, 3) clouds; ValueError when an input is unusable."""
        return self.register_features(self.features(src_points), self.features(tgt_points))

    def register_features(self, src: CloudFeatures, tgt: CloudFeatures,
                          prior: np.ndarray | None = None,
                          reused_target: bool = False) -> RegistrationResult:
        """Register prepared clouds. `prior` (4x4), when given, is tried by ICP alone if the
        global estimate is not verified (constant-velocity odometry), instead of escalating.
        `reused_target`: the target's features were paid for by an earlier registration, so
        its stage times are left out of this one's timings.

        Adaptive effort: when the first attempt does not verify, the escalation steps
        (effort.*) run in order until one verifies or effort.time_budget_ms is spent; the
        timings carry escalate_<step> for each one that ran.
        """
        t_start = time.perf_counter()
        timings = {f'src_{k}': v for k, v in src.timings_ms.items()}
        if not reused_target:
            timings.update({f'tgt_{k}': v for k, v in tgt.timings_ms.items()})
        eff = self.config.effort
        first = self._attempt('first', src, tgt, self.config.correspondences.mutual,
                              self.config.nsm, self.scorer, timings)
        attempts = [first]
        best = first
        need_rivals = eff.top_k > 1
        rivals: list[_Candidate] = []
        degenerate = min(src.constraint, tgt.constraint) < self.config.acceptance.min_constraint
        if not _ok(first) and prior is not None and first.corr is not None:
            t0 = time.perf_counter()
            cand = self._judge(src, tgt, first.corr, prior, 1.0, 'prior+icp')
            timings['escalate_prior'] = 1e3 * (time.perf_counter() - t0)
            if cand.note == 'prior+icp' and cand.accepted:
                best = _Attempt('prior', src, tgt, first.corr, first.estimate, cand)
                attempts.append(best)
        elif not _ok(first) and not degenerate:
            for step in self._escalation_steps():
                if 1e3 * (time.perf_counter() - t_start) > eff.time_budget_ms:
                    break
                if step == 'rivals' and not _has_rivals(first, self.config.acceptance):
                    continue
                t0 = time.perf_counter()
                if step == 'rivals':
                    rivals = self._rivals(first, max(eff.rivals, eff.top_k - 1))
                    won = [c for c in rivals if c.accepted]
                    trial = _Attempt('rivals', src, tgt, first.corr, first.estimate,
                                     max(won, key=_conf) if won else None)
                else:
                    trial = self._escalate(step, src, tgt)
                timings[f'escalate_{step}'] = 1e3 * (time.perf_counter() - t0)
                attempts.append(trial)
                if _ok(trial):
                    best = trial
                    break
            if not _ok(best):            # nothing verified: report the most confident try
                tried = [a for a in attempts if a.chosen is not None]
                best = max(tried, key=lambda a: _conf(a.chosen)) if tried else first
        unsure = _ok(best) and _conf(best.chosen) < eff.sure_confidence
        # A sure pose with a well-supported runner-up of another mode (a symmetric or
        # repetitive scene) is checked against its rivals too: it may be the true pose (room/748)
        # (score_gap costs 1-4 ms: once per chosen pose, again only when a promotion changes it)
        gap = self._score_gap(best)
        contested = _ok(best) and not unsure and gap < eff.rival_gap
        unreproduced = ''
        if (need_rivals or unsure or contested) and not rivals and best.estimate is not None:
            t0 = time.perf_counter()
            # a contested sure pose pays for effort.rival_tries ICP runs at most, not for as
            # many as it takes to find effort.rivals distinct ones (18, 3 s on room/501)
            tries = eff.rival_tries if contested and not (need_rivals or unsure) else None
            rivals = self._rivals(best, max(eff.rivals, eff.top_k - 1), far=True, tries=tries)
            timings['rivals'] = 1e3 * (time.perf_counter() - t0)
        if (unsure or contested) and rivals:
            best, rivals, promoted = self._promoted(best, rivals)
            if promoted:
                contested, gap = True, self._score_gap(best)
            unsure = _conf(best.chosen) < eff.sure_confidence
        if (unsure and eff.doubt_unsure and 'keypoints' in self._escalation_steps()
                and 'keypoints' not in (a.name for a in attempts)
                and not self._rival_of(best.chosen, rivals)):
            # A right pose's hypotheses can carry few FPFH inliers, so that no runner-up is
            # near it: the wider search finds it when it exists (synthetic room/201). Like the
            # runner-ups, this judges a pose already found, so time_budget_ms does not skip it
            # (a budget spent on a loaded machine would wave unsure poses through).
            t0 = time.perf_counter()
            doubt = self._escalate('keypoints', src, tgt)
            timings['doubt_keypoints'] = 1e3 * (time.perf_counter() - t0)
            if doubt.chosen is not None:
                origin = f'found by the {eff.keypoints}-keypoint search'
                rivals = rivals + [dataclasses.replace(doubt.chosen, origin=origin)]
            unreproduced = self._unreproduced(best.chosen, doubt)
            # the wider search's pose may be the true one (room/201: 0.986 against 0.859, and
            # tighter): it replaces the unsure choice like a runner-up, which it came from
            best, rivals, promoted = self._promoted(best, rivals)
            if promoted:
                contested, unreproduced, gap = True, '', self._score_gap(best)
        return self._result(best, attempts, rivals, timings, unreproduced, contested, gap)

    # --- private steps ------------------------------------------------------------------------
    def _escalation_steps(self) -> list[str]:
        eff = self.config.effort
        steps = ['rivals'] if eff.rivals > 0 else []
        if not self.config.correspondences.mutual:
            steps.append('mutual')
        if eff.max_seeds > self.config.nsm.max_seeds:
            steps.append('seeds')
        if eff.keypoints > self.config.features.num_keypoints:
            steps.append('keypoints')
        if eff.other_scorer:
            steps.append('scorer')
        return steps

    def _escalate(self, step: str, src: CloudFeatures, tgt: CloudFeatures) -> _Attempt:
        cfg, eff = self.config, self.config.effort
        more_seeds = dataclasses.replace(cfg.nsm, max_seeds=eff.max_seeds, seed_ratio=1.0)
        mutual = cfg.correspondences.mutual
        if step == 'mutual':
            return self._attempt(step, src, tgt, True, cfg.nsm, self.scorer)
        if step == 'seeds':
            return self._attempt(step, src, tgt, mutual, more_seeds, self.scorer)
        if step == 'keypoints':
            return self._attempt(step, with_keypoints(src, eff.keypoints, cfg),
                                 with_keypoints(tgt, eff.keypoints, cfg), mutual, more_seeds,
                                 self.scorer)
        available, other = self._other_scorer()
        if not available:
            return _Attempt(step, src, tgt, None, None, None, 'other scorer unavailable')
        return self._attempt(step, src, tgt, mutual, cfg.nsm, other)

    def _other_scorer(self) -> tuple[bool, InlierScorer | None]:
        """(available, scorer) of the scorer not configured: nsm <-> shipped GPI-Net."""
        if self._other is None:
            if self.scorer is not None:
                self._other = (True, None)
            else:
                try:
                    self._other = (True, load_scorer(dataclasses.replace(
                        self.config, estimator=dataclasses.replace(self.config.estimator,
                                                                   method='gpinet'))))
                except (ValueError, OSError):
                    self._other = (False, None)
        return self._other

    def _attempt(self, name: str, src: CloudFeatures, tgt: CloudFeatures, mutual: bool,
                 nsm: NSMConfig, scorer: InlierScorer | None,
                 timings: dict | None = None) -> _Attempt:
        """Match -> estimate -> ICP -> pre-filters -> verification; stage times into
        `timings` when given (the first attempt)."""
        stages: dict = {}
        t0 = time.perf_counter()
        corr = correspondence_xyz(src, tgt, match_features(src, tgt, mutual))
        t1 = time.perf_counter()
        stages['match'] = 1e3 * (t1 - t0)
        if len(corr) < max(3, self.config.acceptance.min_inliers):
            if timings is not None:
                timings.update(stages)
            return _Attempt(name, src, tgt, corr, None, None,
                            f'only {len(corr)} correspondences')
        est = estimate_pose(corr, nsm, scorer, self.config.estimator.device)
        stages['estimate'] = 1e3 * (time.perf_counter() - t1)
        cand = self._judge(src, tgt, corr, est.transform, est.agreement, 'icp', stages)
        if timings is not None:
            timings.update(stages)
        return _Attempt(name, src, tgt, corr, est, cand)

    def _rivals(self, attempt: _Attempt, count: int, far: bool = False,
                tries: int | None = None) -> list[_Candidate]:
        """Refine and verify the `count` best hypotheses distinct from the chosen pose (ICP
        can bring several onto one pose: then further ones are tried, at most `tries` in
        all); far: rivals of an accepted pose, which may keep an ICP pose beyond
        max_correction_* (_judge)."""
        est, chosen, eff = attempt.estimate, attempt.chosen, self.config.effort
        if est is None or chosen is None or count <= 0:
            return []
        out: list[_Candidate] = []
        tried = 0
        for i in distinct_order(est.hypotheses, est.support, eff.distinct_deg, eff.distinct_m):
            if len(out) >= count or (tries is not None and tried >= tries):
                break
            if self._near_any(est.hypotheses[i], [chosen.transform]):
                continue
            if far and same_mode(attempt.corr, est.hypotheses[i], chosen.mode,
                                 self.config.nsm.inlier_threshold, eff.same_mode_share):
                continue        # the accepted pose itself, from another seed: ICP is wasted
            tried += 1
            T = refine_hypothesis(attempt.corr, est.hypotheses[i], self.config.nsm)
            kept = [c.transform for c in [chosen] + out]
            cand = self._judge(attempt.src, attempt.tgt, attempt.corr, T, est.agreement, 'icp',
                               far=far, known=kept)
            if cand is not None and not self._near_any(cand.transform, kept):
                out.append(cand)
        return out

    def _judge(self, src: CloudFeatures, tgt: CloudFeatures, corr: np.ndarray,
               T_est: np.ndarray, agreement: float, note: str,
               stages: dict | None = None, far: bool = False,
               known: list[np.ndarray] | None = None) -> _Candidate | None:
        """The candidate of one estimate after ICP; None, unverified, when every pose ICP
        could leave it at is near one of `known` (a rival that converged onto the chosen
        pose: its verification would be wasted)."""
        t0 = time.perf_counter()
        T, icp_note, T_far = self._icp_far(src, tgt, T_est)
        if known and self._near_any(T, known) and (
                not far or T_far is None or self._near_any(T_far, known)):
            return None
        if note == 'prior+icp' and icp_note == 'icp':
            icp_note = note
        t1 = time.perf_counter()
        cand = self._verified(src, tgt, corr, T, agreement, icp_note)
        if far and T_far is not None and not cand.accepted:
            # ICP went beyond max_correction_*: home from 10-20 deg off (room/748's true pose
            # among its runner-ups) or a slide to a chance fit. Only a rival of an accepted
            # pose may keep it, as it must then beat that pose (_promoted); for first attempts
            # such poses accepted two wrong ones (room/754, room/548_overlap_cropped)
            far_cand = self._verified(src, tgt, corr, T_far, agreement,
                                      'icp beyond max_correction')
            if far_cand.accepted:
                cand = far_cand
        if stages is not None:
            stages.update(icp=1e3 * (t1 - t0), verify=1e3 * (time.perf_counter() - t1))
        cand.mode_mask = cand.mask | inlier_labels(corr, T_est, self.config.nsm.inlier_threshold)
        return cand

    def _score_gap(self, attempt: _Attempt) -> float:
        """score_gap of the attempt's chosen pose; 1.0 without an estimate or a pose."""
        est, cand = attempt.estimate, attempt.chosen
        if est is None or cand is None:
            return 1.0
        return score_gap(est, cand.corr, cand.transform, cand.mode, self.config.effort,
                         self.config.nsm.inlier_threshold)

    def _near_any(self, T: np.ndarray, poses: list[np.ndarray]) -> bool:
        eff = self.config.effort
        return any(not distinct(T, P, eff.distinct_deg, eff.distinct_m) for P in poses)

    def _verified(self, src: CloudFeatures, tgt: CloudFeatures, corr: np.ndarray,
                  T: np.ndarray, agreement: float, note: str) -> _Candidate:
        """Pre-filters, then verification (skipped when a pre-filter fails)."""
        mask = inlier_labels(corr, T, self.config.nsm.inlier_threshold)
        prefilter = self._prefilter(mask, agreement)
        if prefilter:
            v = Verification(0.0, False, f'pre-filter: {prefilter}', {}, 0.0)
        else:
            v = verify(src, tgt, T, self.config)
        return _Candidate(T, corr, mask, agreement, note, v, prefilter)

    def _icp(self, src: CloudFeatures, tgt: CloudFeatures,
             T: np.ndarray) -> tuple[np.ndarray, str]:
        return self._icp_far(src, tgt, T)[:2]

    def _icp_far(self, src: CloudFeatures, tgt: CloudFeatures,
                 T: np.ndarray) -> tuple[np.ndarray, str, np.ndarray | None]:
        """(pose, note, far): ICP's pose within refine.max_correction_*, else the estimate
        itself and ICP's pose as `far` (None when ICP stayed within them or failed)."""
        ref = self.config.refine
        if ref.icp == 'none':
            return T, 'no icp', None
        T_icp = icp_align(src.icp, tgt.icp, T, ref)
        if T_icp is None:
            return T, 'icp rejected', None
        if beyond_correction(T_icp, T, ref):
            return T, 'icp rejected', T_icp
        return T_icp, 'icp', None

    def _prefilter(self, mask: np.ndarray, agreement: float) -> str:
        """The old inlier criteria, now cheap pre-filters before verification."""
        acc = self.config.acceptance
        n, ratio = int(mask.sum()), float(mask.mean()) if len(mask) else 0.0
        reasons = []
        if n < acc.min_inliers:
            reasons.append(f'{n} inliers < acceptance.min_inliers {acc.min_inliers}')
        if ratio < acc.min_inlier_ratio:
            reasons.append(f'inlier ratio {ratio:.3f} < acceptance.min_inlier_ratio '
                           f'{acc.min_inlier_ratio}')
        if agreement < acc.min_agreement:
            reasons.append(f'hypothesis agreement {agreement:.2f} < acceptance.min_agreement '
                           f'{acc.min_agreement}')
        return '; '.join(reasons)

    def _distinct_from(self, cand: _Candidate, rivals: list[_Candidate]) -> list[_Candidate]:
        eff = self.config.effort
        return [c for c in rivals if c is not cand and distinct(
            c.transform, cand.transform, eff.distinct_deg, eff.distinct_m)]

    def _unreproduced(self, cand: _Candidate, doubt: _Attempt) -> str:
        """Why the wider search does not reproduce `cand`, or '': none of its hypotheses
        comes near the pose. A real alignment has FPFH support at any keypoint budget, so some
        of the wider search's seeds land near it; a chance fit of two different box rooms,
        held up by their walls, has none (synthetic rooms/760_vs_761, rooms/764_vs_765)."""
        est, eff = doubt.estimate, self.config.effort
        if est is None or not len(est.hypotheses) or not distinct_mask(
                est.hypotheses, cand.transform, eff.distinct_deg, eff.distinct_m).all():
            return ''
        if doubt.chosen is not None and not distinct(doubt.chosen.transform, cand.transform,
                                                     eff.distinct_deg, eff.distinct_m):
            return ''                       # refined onto the pose from farther away
        return (f'not reproduced: none of the {len(est.hypotheses)} hypotheses of the '
                f'{eff.keypoints}-keypoint search comes within {eff.distinct_deg:g} deg / '
                f'{eff.distinct_m:g} m of this pose (confidence {_conf(cand):.3f} < '
                f'effort.sure_confidence {eff.sure_confidence})')

    def _rival_of(self, cand: _Candidate, rivals: list[_Candidate]) -> _Candidate | None:
        """The most confident distinct rival that makes `cand` ambiguous, if any: it verifies
        about as well (within effort.ambiguity_margin) and fits about as tightly
        (fits_as_tightly): a wrong pose that slides along a room's walls gains overlap from
        chance partners, not tightness."""
        eff, v = self.config.effort, cand.verification
        close = [c for c in self._distinct_from(cand, rivals)
                 if _conf(c) > v.confidence - eff.ambiguity_margin
                 and fits_as_tightly(c.verification, v, eff.ambiguity_tight_z)]
        return max(close, key=_conf) if close else None

    def _promoted(self, best: _Attempt,
                  rivals: list[_Candidate]) -> tuple[_Attempt, list[_Candidate], bool]:
        """(attempt, rivals, promoted): the most confident accepted distinct rival replaces
        the chosen pose when it verifies higher and fits about as tightly (a looser rival
        gained its overlap from chance partners: the ambiguity test lets the tighter choice
        stand). The old choice becomes a rival, which makes the new one ambiguous unless it
        fits clearly less tightly."""
        chosen, z = best.chosen, self.config.effort.ambiguity_tight_z
        better = [c for c in self._distinct_from(chosen, rivals)
                  if c.accepted and _conf(c) > _conf(chosen)
                  and fits_as_tightly(c.verification, chosen.verification, z)]
        if not better:
            return best, rivals, False
        winner = max(better, key=_conf)
        old = dataclasses.replace(chosen, origin='the first choice')
        rest = [c for c in rivals if c is not winner] + [old]
        winner = dataclasses.replace(winner, origin=(
            f'{winner.origin or "a runner-up"}, promoted over the first choice (confidence '
            f'{_conf(chosen):.3f})'))
        return dataclasses.replace(best, chosen=winner), rest, True

    def _result(self, best: _Attempt, attempts: list[_Attempt], rivals: list[_Candidate],
                timings: dict, unreproduced: str = '', contested: bool = False,
                gap: float | None = None) -> RegistrationResult:
        """contested: the chosen pose must beat its rivals even when sure (a well-supported
        runner-up of another mode, or a rival promoted over the first choice); gap: its
        score_gap when the caller has it (computed here otherwise)."""
        timings = dict(timings, total=sum(timings.values()))
        names = tuple(a.name for a in attempts)
        trail = f' [{",".join(names[1:])}]' if len(names) > 1 else ''
        constraint = min(best.src.constraint, best.tgt.constraint)
        cand = best.chosen
        if cand is None:
            why = best.why or first_reason(attempts)
            corr = best.corr if best.corr is not None else np.zeros((0, 6), np.float32)
            return RegistrationResult(np.eye(4), False, f'{self.method}{trail}: {why}', corr,
                                      np.zeros(len(corr), bool), 0.0, constraint, self.method,
                                      timings, attempts=names)
        v = cand.verification
        success = cand.accepted
        acc, eff = self.config.acceptance, self.config.effort
        others = self._distinct_from(cand, rivals)
        rival = self._rival_of(cand, rivals)
        if success and (v.confidence < eff.sure_confidence or contested) and rival is not None:
            d_rot, d_trans = pose_errors(rival.transform, cand.transform)
            success = False
            mr = rival.verification.measurements
            found = f', {rival.origin}' if rival.origin else ''
            text = (f'ambiguous: a distinct pose ({d_rot:.0f} deg, {d_trans:.2f} m away{found}) '
                    f'verifies with confidence {_conf(rival):.3f} against {v.confidence:.3f} '
                    f'(effort.ambiguity_margin {eff.ambiguity_margin}) and fits as tightly '
                    f'(tight share {mr.get("tight_share", float("nan")):.3f} against '
                    f'{v.measurements.get("tight_share", float("nan")):.3f})')
        elif success and unreproduced:
            success, text = False, unreproduced
        elif success:
            text = f'ok (confidence {v.confidence:.3f}{"; " + cand.origin if cand.origin else ""})'
        elif (constraint < acc.min_constraint and 'degenerate' not in v.reason
              and acc.max_slide == 0):
            text = (f'degenerate geometry (constraint {constraint:.3f} < '
                    f'acceptance.min_constraint {acc.min_constraint}: plane, line or '
                    f'corridor); {cand.prefilter or v.reason}')
        else:
            text = cand.prefilter or v.reason
        message = f'{self.method}+{cand.note}{trail}: {text}'
        conf_gap, alternatives = None, ()
        if gap is None:
            gap = self._score_gap(best)
        if others:
            conf_gap = v.confidence - max(c.verification.confidence for c in others)
        if eff.top_k > 1:
            pool = ([cand] if success else []) + sorted(
                (c for c in others if c.accepted), key=_conf, reverse=True)
            alternatives = tuple(Hypothesis(c.transform, int(c.mask.sum()), c.verification)
                                 for c in pool[:eff.top_k])
        return RegistrationResult(cand.transform, success, message, cand.corr, cand.mask,
                                  cand.agreement, constraint, self.method, timings, v,
                                  gap, conf_gap, alternatives, names)


def _ok(attempt: _Attempt) -> bool:
    return attempt.chosen is not None and attempt.chosen.accepted


def _has_rivals(attempt: _Attempt, acc) -> bool:
    """Runner-ups can pass the pre-filters only when the best hypothesis could."""
    est = attempt.estimate
    return est is not None and len(est.support) > 1 and int(est.support.max()) >= acc.min_inliers


def _conf(cand: _Candidate) -> float:
    return cand.verification.confidence


def first_reason(attempts: list[_Attempt]) -> str:
    return next((a.why for a in attempts if a.why), 'no estimate')
