"""What one registration returns: the pose, the verdict and the numbers behind it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import pose_errors
from .verification import Verification


@dataclass(frozen=True)
class Hypothesis:
    """A refined and verified pose (RegistrationResult.alternatives)."""

    transform: np.ndarray       # (4, 4) T_target_source
    num_inliers: int            # correspondences under nsm.inlier_threshold
    verification: Verification


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of one registration; `transform` maps source points into the target frame.

    `success` is core/decision.decide's verdict (pre-filters, verification, ambiguity, doubt;
    `message` says which rule decided); `verification` holds the confidence and measurements.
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
    # hypotheses.same_mode) / the best support (the chosen one's unless a runner-up was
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
            if self.verification.note:
                out['verify_note'] = self.verification.note
        return out

    def errors(self, T_gt: np.ndarray) -> tuple[float, float]:
        """(RE degrees, TE metres) against a reference transform."""
        return pose_errors(self.transform, T_gt)
