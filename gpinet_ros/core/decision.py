"""The accept / refuse decision of one registration: each rule once, with its reason.

A registration's poses reach this module as `Candidate`s: a pose after ICP, put through the
inlier pre-filters (`prefilter`) and verified on the dense clouds (core/verification.py). The
verdict on the chosen pose is formed by `decide` and nowhere else; the other functions here are
the rules that tell the orchestration (core/pipeline.py) which poses to look at before it asks:

- unsure (`is_unsure`): an accepted pose under effort.sure_confidence. Verification
  confidence is calibrated, so a pose at 0.8 is wrong about one time in five: it must beat
  the distinct poses the estimate also supports (its rivals) before it is believed.
- contested (`is_contested`): a sure pose whose best hypothesis of another mode has nearly its
  FPFH support (score_gap under effort.rival_gap). A symmetric or repetitive scene supports
  several rigid motions about equally, and then the verification of one of them, however
  high, says nothing about the others: they are verified too.
- promotion (`promote`): a distinct accepted rival that verifies higher and fits about as
  tightly replaces the chosen pose; the old choice becomes a rival.
- doubt (`should_doubt`): an unsure pose that no runner-up makes ambiguous is checked against
  the widest search, as a right pose's hypotheses can carry too few FPFH inliers to be among
  the runner-ups of the first search.
- not reproduced (`unreproduced`): a real alignment has FPFH support at any keypoint budget,
  so some of the wider search's hypotheses land near it; an unsure pose that none of them
  comes near is a chance fit (two different box rooms held together by their walls).
- ambiguity (`rival_of`): an unsure or contested pose is refused when a distinct rival
  verifies within effort.ambiguity_margin and fits about as tightly (fits_as_tightly): the
  data cannot tell the two apart. A rival whose pairs spread over the radius gained its
  overlap from chance partners and does not count.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import GPINetConfig
from .geometry import pose_errors
from .hypotheses import distinct, distinct_mask, PoseEstimate
from .verification import fits_as_tightly, Verification


@dataclass(frozen=True)
class DecisionParams:
    """What the rules read, from the config (decision_params)."""

    min_inliers: int                # acceptance.*: the pre-filters
    min_inlier_ratio: float
    min_agreement: float
    min_constraint: float           # acceptance.min_constraint / max_slide: degeneracy text
    max_slide: float
    sure_confidence: float          # effort.*: unsure, contested, ambiguity, doubt
    ambiguity_margin: float
    ambiguity_tight_z: float
    rival_gap: float
    doubt_unsure: bool
    distinct_deg: float
    distinct_m: float
    keypoints: int                  # the wider search's keypoint budget (not reproduced)


def decision_params(config: GPINetConfig) -> DecisionParams:
    acc, eff = config.acceptance, config.effort
    return DecisionParams(acc.min_inliers, acc.min_inlier_ratio, acc.min_agreement,
                          acc.min_constraint, acc.max_slide, eff.sure_confidence,
                          eff.ambiguity_margin, eff.ambiguity_tight_z, eff.rival_gap,
                          eff.doubt_unsure, eff.distinct_deg, eff.distinct_m, eff.keypoints)


@dataclass
class Candidate:
    """One pose on its way to a verdict: refined, pre-filtered, verified."""

    transform: np.ndarray           # (4, 4) T_target_source
    corr: np.ndarray
    mask: np.ndarray
    agreement: float
    note: str       # 'icp', 'icp rejected', 'no icp', 'prior+icp', 'icp beyond max_correction'
    verification: Verification
    prefilter: str                  # '' or why the inlier pre-filters failed
    origin: str = ''                # where a rival came from, when not the runner-ups
    # inliers of the pose or of the estimate ICP refined into it: the correspondences its mode
    # rests on (hypotheses.same_mode), as ICP can move an estimate beyond the inlier threshold
    mode_mask: np.ndarray | None = None

    @property
    def mode(self) -> np.ndarray:
        return self.mask if self.mode_mask is None else self.mode_mask

    @property
    def accepted(self) -> bool:
        return not self.prefilter and self.verification.accepted

    @property
    def confidence(self) -> float:
        return self.verification.confidence


@dataclass
class Attempt:
    """One search (matching, estimate, the chosen pose) and where it stands."""

    name: str
    src: Any                        # CloudFeatures
    tgt: Any
    corr: np.ndarray | None
    estimate: PoseEstimate | None
    chosen: Candidate | None        # None: too few correspondences for an estimate
    why: str = ''

    @property
    def ok(self) -> bool:
        return self.chosen is not None and self.chosen.accepted


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    rule: str       # 'ok', 'no estimate', 'ambiguous', 'not reproduced', 'degenerate', 'refused'
    text: str       # the reason, with its numbers


def confidence(cand: Candidate) -> float:
    """The sort key of candidates: their verification's confidence."""
    return cand.confidence


def prefilter(mask: np.ndarray, agreement: float, p: DecisionParams) -> str:
    """Why a pose fails the inlier pre-filters ('' when it passes): cheap tests that spare
    the verification poses with too little FPFH support to be right."""
    n, ratio = int(mask.sum()), float(mask.mean()) if len(mask) else 0.0
    reasons = []
    if n < p.min_inliers:
        reasons.append(f'{n} inliers < acceptance.min_inliers {p.min_inliers}')
    if ratio < p.min_inlier_ratio:
        reasons.append(f'inlier ratio {ratio:.3f} < acceptance.min_inlier_ratio '
                       f'{p.min_inlier_ratio}')
    if agreement < p.min_agreement:
        reasons.append(f'hypothesis agreement {agreement:.2f} < acceptance.min_agreement '
                       f'{p.min_agreement}')
    return '; '.join(reasons)


def has_rivals(attempt: Attempt, p: DecisionParams) -> bool:
    """Runner-ups can pass the pre-filters only when the best hypothesis could."""
    est = attempt.estimate
    return est is not None and len(est.support) > 1 and int(est.support.max()) >= p.min_inliers


def is_unsure(cand: Candidate | None, p: DecisionParams) -> bool:
    return cand is not None and cand.accepted and cand.confidence < p.sure_confidence


def is_contested(cand: Candidate | None, gap: float, p: DecisionParams) -> bool:
    """A sure pose with a well-supported hypothesis of another mode (score_gap < rival_gap)."""
    return (cand is not None and cand.accepted and not is_unsure(cand, p)
            and gap < p.rival_gap)


def distinct_from(cand: Candidate, rivals: list[Candidate],
                  p: DecisionParams) -> list[Candidate]:
    return [c for c in rivals if c is not cand and distinct(
        c.transform, cand.transform, p.distinct_deg, p.distinct_m)]


def rival_of(cand: Candidate, rivals: list[Candidate], p: DecisionParams) -> Candidate | None:
    """The most confident distinct rival that makes `cand` ambiguous, if any: it verifies
    within effort.ambiguity_margin of it and fits about as tightly."""
    v = cand.verification
    close = [c for c in distinct_from(cand, rivals, p)
             if c.confidence > v.confidence - p.ambiguity_margin
             and fits_as_tightly(c.verification, v, p.ambiguity_tight_z)]
    return max(close, key=confidence) if close else None


def should_doubt(cand: Candidate | None, rivals: list[Candidate], p: DecisionParams) -> bool:
    """An unsure pose that no rival makes ambiguous goes to the wider search (doubt_unsure)."""
    return p.doubt_unsure and is_unsure(cand, p) and rival_of(cand, rivals, p) is None


def promote(best: Attempt, rivals: list[Candidate],
            p: DecisionParams) -> tuple[Attempt, list[Candidate], bool]:
    """(attempt, rivals, promoted): the most confident accepted distinct rival replaces the
    chosen pose when it verifies higher and fits about as tightly (a looser rival gained its
    overlap from chance partners). The old choice becomes a rival, which makes the new one
    ambiguous unless it fits clearly less tightly."""
    chosen = best.chosen
    better = [c for c in distinct_from(chosen, rivals, p)
              if c.accepted and c.confidence > chosen.confidence
              and fits_as_tightly(c.verification, chosen.verification, p.ambiguity_tight_z)]
    if not better:
        return best, rivals, False
    winner = max(better, key=confidence)
    old = dataclasses.replace(chosen, origin='the first choice')
    rest = [c for c in rivals if c is not winner] + [old]
    winner = dataclasses.replace(winner, origin=(
        f'{winner.origin or "a runner-up"}, promoted over the first choice (confidence '
        f'{chosen.confidence:.3f})'))
    return dataclasses.replace(best, chosen=winner), rest, True


def unreproduced(cand: Candidate, doubt: Attempt, p: DecisionParams) -> str:
    """Why the wider search `doubt` does not reproduce `cand`, or '': none of its hypotheses
    comes within distinct_deg / distinct_m of the pose, and its own choice is not the pose
    either (refined onto it from farther away)."""
    est = doubt.estimate
    if est is None or not len(est.hypotheses) or not distinct_mask(
            est.hypotheses, cand.transform, p.distinct_deg, p.distinct_m).all():
        return ''
    if doubt.chosen is not None and not distinct(doubt.chosen.transform, cand.transform,
                                                 p.distinct_deg, p.distinct_m):
        return ''
    return (f'not reproduced: none of the {len(est.hypotheses)} hypotheses of the '
            f'{p.keypoints}-keypoint search comes within {p.distinct_deg:g} deg / '
            f'{p.distinct_m:g} m of this pose (confidence {cand.confidence:.3f} < '
            f'effort.sure_confidence {p.sure_confidence})')


def decide(chosen: Candidate | None, rivals: list[Candidate], p: DecisionParams, *,
           constraint: float = 1.0, contested: bool = False, doubt: Attempt | None = None,
           why: str = 'no estimate') -> Verdict:
    """The verdict on the chosen pose.

    rivals: the other verified poses (those not distinct from the chosen one are ignored);
    constraint: the smaller constraint score of both clouds; contested: the pose must beat
    its rivals even when sure (is_contested, or a rival was promoted over the first choice);
    doubt: the wider search that checked this very pose (should_doubt), if one ran; why: the
    reason when there is no pose at all.

    Accepted when the pose passes the pre-filters and the verification, and, when it is
    unsure or contested, no distinct rival makes it ambiguous, and, when doubted, the wider
    search reproduces it.
    """
    if chosen is None:
        return Verdict(False, 'no estimate', why)
    v = chosen.verification
    if chosen.accepted:
        rival = rival_of(chosen, rivals, p) if (
            v.confidence < p.sure_confidence or contested) else None
        if rival is not None:
            d_rot, d_trans = pose_errors(rival.transform, chosen.transform)
            mr = rival.verification.measurements
            found = f', {rival.origin}' if rival.origin else ''
            return Verdict(False, 'ambiguous', (
                f'ambiguous: a distinct pose ({d_rot:.0f} deg, {d_trans:.2f} m away{found}) '
                f'verifies with confidence {rival.confidence:.3f} against {v.confidence:.3f} '
                f'(effort.ambiguity_margin {p.ambiguity_margin}) and fits as tightly '
                f'(tight share {mr.get("tight_share", float("nan")):.3f} against '
                f'{v.measurements.get("tight_share", float("nan")):.3f})'))
        missing = unreproduced(chosen, doubt, p) if doubt is not None else ''
        if missing:
            return Verdict(False, 'not reproduced', missing)
        origin = '; ' + chosen.origin if chosen.origin else ''
        return Verdict(True, 'ok', f'ok (confidence {v.confidence:.3f}{origin})')
    refusal = chosen.prefilter or v.reason
    if constraint < p.min_constraint and 'degenerate' not in v.reason and p.max_slide == 0:
        # a pose refused for other reasons on clouds the score calls degenerate: say so first
        return Verdict(False, 'degenerate', (
            f'degenerate geometry (constraint {constraint:.3f} < acceptance.min_constraint '
            f'{p.min_constraint}: plane, line or corridor); {refusal}'))
    return Verdict(False, 'refused', refusal)
