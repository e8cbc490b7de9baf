"""Registration pipeline: FPFH front end -> inlier scores -> NSM pose -> ICP -> verification.

`Registrator` handles one pair: it runs the searches (core/hypotheses.py) and the checks that
the decision rules ask for, and core/decision.py forms the verdict. A stream of scans is
core/odometry.py's `OdometryEstimator` (tracking first, this pipeline when tracking cannot be
trusted).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from . import decision as rules
from .config import GPINetConfig, NSMConfig
from .correspondences import correspondence_xyz, match_features
from .decision import Attempt, Candidate, decide, decision_params
from .features import CloudFeatures, compute_features, with_keypoints
from .geometry import inlier_labels
from .hypotheses import (distinct, distinct_order, estimate_pose, InlierScorer, load_scorer,
                         refine_hypothesis, same_mode, score_gap, twin_starts)
from .profiles import AUTO
from .refine import icp_within_correction
from .result import Hypothesis, RegistrationResult
from .verification import Verification, verify, verify_params


class Registrator:
    """Registers one source cloud to one target cloud with a fixed config."""

    def __init__(self, config: GPINetConfig, scorer: InlierScorer | None = None) -> None:
        if config.profile == AUTO:
            raise ValueError("profile 'auto' is resolved on the data first "
                             '(core.auto.resolve_auto(config, src_points, tgt_points))')
        self.config = config.validate()
        self.fallback_reason = ''
        self.verify_params = verify_params(config)      # loads and checks the model file
        self.rules = decision_params(config)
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
        (effort.*) run in order until one verifies or effort.max_attempts have run; the
        timings carry escalate_<step> for each one that ran. The budget counts attempts, not
        time, so the decision does not depend on the machine's load; effort.max_time_ms only
        caps a runaway escalation (the message says what it left out). Then the decision
        rules (core/decision.py) say which rivals to verify, and decide gives the verdict.
        """
        t_start = time.perf_counter()
        timings = {f'src_{k}': v for k, v in src.timings_ms.items()}
        if not reused_target:
            timings.update({f'tgt_{k}': v for k, v in tgt.timings_ms.items()})
        eff, p = self.config.effort, self.rules
        first = self._attempt('first', src, tgt, self.config.correspondences.mutual,
                              self.config.nsm, self.scorer, timings)
        attempts = [first]
        best = first
        need_rivals = eff.top_k > 1
        rivals: list[Candidate] = []
        capped = ''
        degenerate = min(src.constraint, tgt.constraint) < self.config.acceptance.min_constraint
        if not first.ok and prior is not None and first.corr is not None:
            t0 = time.perf_counter()
            cand = self._judge(src, tgt, first.corr, prior, 1.0, 'prior+icp')
            timings['escalate_prior'] = 1e3 * (time.perf_counter() - t0)
            if cand.note == 'prior+icp' and cand.accepted:
                best = Attempt('prior', src, tgt, first.corr, first.estimate, cand)
                attempts.append(best)
        elif not first.ok and not degenerate:
            steps = self._escalation_steps()
            for k, step in enumerate(steps):
                spent = 1e3 * (time.perf_counter() - t_start)
                if len(attempts) > eff.max_attempts:
                    break
                if spent > eff.max_time_ms:
                    capped = (f'; escalation stopped by the wall-clock cap after {spent:.0f} ms '
                              f'(effort.max_time_ms {eff.max_time_ms:g}), not run: '
                              f'{",".join(steps[k:])}')
                    break
                if step == 'rivals' and not rules.has_rivals(first, p):
                    continue
                t0 = time.perf_counter()
                if step == 'rivals':
                    rivals = self._rivals(first, max(eff.rivals, eff.top_k - 1))
                    won = [c for c in rivals if c.accepted]
                    trial = Attempt('rivals', src, tgt, first.corr, first.estimate,
                                    max(won, key=rules.confidence) if won else None)
                else:
                    trial = self._escalate(step, src, tgt)
                timings[f'escalate_{step}'] = 1e3 * (time.perf_counter() - t0)
                attempts.append(trial)
                if trial.ok:
                    best = trial
                    break
            if not best.ok:              # nothing verified: report the most confident try
                tried = [a for a in attempts if a.chosen is not None]
                best = max(tried, key=lambda a: a.chosen.confidence) if tried else first
        unsure = rules.is_unsure(best.chosen, p)
        # (score_gap costs 1-4 ms: once per chosen pose, again only when a promotion changes it)
        gap = self._score_gap(best)
        contested = rules.is_contested(best.chosen, gap, p)
        doubt = None
        if (need_rivals or unsure or contested) and not rivals and best.estimate is not None:
            t0 = time.perf_counter()
            # a contested sure pose pays for effort.rival_tries ICP runs at most, not for as
            # many as it takes to find effort.rivals distinct ones
            tries = eff.rival_tries if contested and not (need_rivals or unsure) else None
            rivals = self._rivals(best, max(eff.rivals, eff.top_k - 1), far=True, tries=tries)
            timings['rivals'] = 1e3 * (time.perf_counter() - t0)
        if (unsure or contested) and rivals:
            best, rivals, promoted = rules.promote(best, rivals, p)
            if promoted:
                contested, gap = True, self._score_gap(best)
        if (rules.should_doubt(best.chosen, rivals, p) and 'keypoints' in self._escalation_steps()
                and 'keypoints' not in (a.name for a in attempts)):
            # Like the runner-ups, this judges a pose already found, so neither
            # effort.max_attempts nor the wall-clock cap skips it.
            t0 = time.perf_counter()
            doubt = self._escalate('keypoints', src, tgt)
            timings['doubt_keypoints'] = 1e3 * (time.perf_counter() - t0)
            if doubt.chosen is not None:
                origin = f'found by the {eff.keypoints}-keypoint search'
                rivals = rivals + [dataclasses.replace(doubt.chosen, origin=origin)]
            # the wider search's pose may be the right one: it replaces the unsure choice like
            # a runner-up, which it came from; the doubt was about the pose it replaced
            best, rivals, promoted = rules.promote(best, rivals, p)
            if promoted:
                contested, doubt, gap = True, None, self._score_gap(best)
        if best.ok and (rules.is_unsure(best.chosen, p) or contested):
            # twins only judge the final choice, never replace it: a probe's pose is no
            # estimate, and one fitting better than the choice makes it ambiguous all the same
            t0 = time.perf_counter()
            rivals = rivals + self._twins(best, rivals)
            timings['twins'] = 1e3 * (time.perf_counter() - t0)
        return self._result(best, attempts, rivals, timings, doubt, contested, gap, capped)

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

    def _escalate(self, step: str, src: CloudFeatures, tgt: CloudFeatures) -> Attempt:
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
            return Attempt(step, src, tgt, None, None, None, 'other scorer unavailable')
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
                 timings: dict | None = None) -> Attempt:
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
            return Attempt(name, src, tgt, corr, None, None,
                           f'only {len(corr)} correspondences')
        est = estimate_pose(corr, nsm, scorer, self.config.estimator.device)
        stages['estimate'] = 1e3 * (time.perf_counter() - t1)
        cand = self._judge(src, tgt, corr, est.transform, est.agreement, 'icp', stages)
        if timings is not None:
            timings.update(stages)
        return Attempt(name, src, tgt, corr, est, cand)

    def _rivals(self, attempt: Attempt, count: int, far: bool = False,
                tries: int | None = None) -> list[Candidate]:
        """Refine and verify the `count` best hypotheses distinct from the chosen pose (ICP
        can bring several onto one pose: then further ones are tried, at most `tries` in
        all); far: rivals of an accepted pose, which may keep an ICP pose beyond
        max_correction_* (_judge)."""
        est, chosen, eff = attempt.estimate, attempt.chosen, self.config.effort
        if est is None or chosen is None or count <= 0:
            return []
        out: list[Candidate] = []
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

    def _twins(self, attempt: Attempt, rivals: list[Candidate]) -> list[Candidate]:
        """The chosen pose's twins a repeating scene allows (hypotheses.twin_starts), each
        refined by ICP and verified like a rival; those ICP brings back to the chosen pose or a
        known rival are dropped unverified. An unsure or contested pose is ambiguous when one
        verifies as well (decision.rival_of); a twin is never promoted in its place."""
        chosen = attempt.chosen
        kept = [chosen.transform] + [c.transform for c in rivals]
        out: list[Candidate] = []
        for S in twin_starts(chosen.transform, attempt.tgt.normals,
                             self.config.acceptance.overlap_radius):
            T, _ = self._icp(attempt.src, attempt.tgt, S)
            if not np.isfinite(T).all() or self._near_any(T, kept):
                continue
            kept.append(T)
            away = np.linalg.norm(T[:3, 3] - chosen.transform[:3, 3])
            cand = self._verified(attempt.src, attempt.tgt, attempt.corr, T,
                                  chosen.agreement, 'icp')
            out.append(dataclasses.replace(cand, origin=f'a twin {away:.2f} m along the least '
                                                        'constrained translation'))
        return out

    def _judge(self, src: CloudFeatures, tgt: CloudFeatures, corr: np.ndarray,
               T_est: np.ndarray, agreement: float, note: str,
               stages: dict | None = None, far: bool = False,
               known: list[np.ndarray] | None = None) -> Candidate | None:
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
            # ICP went beyond max_correction_*: home from a runner-up 10-20 deg off, or a slide
            # to a chance fit, which verification alone cannot tell apart. Only a rival of an
            # accepted pose may keep it, as it must then beat that pose (decision.promote);
            # a first attempt's far pose has nothing to beat, so a chance fit would stand
            far_cand = self._verified(src, tgt, corr, T_far, agreement,
                                      'icp beyond max_correction')
            if far_cand.accepted:
                cand = far_cand
        if stages is not None:
            stages.update(icp=1e3 * (t1 - t0), verify=1e3 * (time.perf_counter() - t1))
        cand.mode_mask = cand.mask | inlier_labels(corr, T_est, self.config.nsm.inlier_threshold)
        return cand

    def _score_gap(self, attempt: Attempt) -> float:
        """score_gap of the attempt's chosen pose; 1.0 without an estimate or a pose."""
        est, cand = attempt.estimate, attempt.chosen
        if est is None or cand is None:
            return 1.0
        eff = self.config.effort
        return score_gap(est, cand.corr, cand.transform, cand.mode, eff.distinct_deg,
                         eff.distinct_m, eff.same_mode_share, self.config.nsm.inlier_threshold)

    def _near_any(self, T: np.ndarray, poses: list[np.ndarray]) -> bool:
        eff = self.config.effort
        return any(not distinct(T, P, eff.distinct_deg, eff.distinct_m) for P in poses)

    def _verified(self, src: CloudFeatures, tgt: CloudFeatures, corr: np.ndarray,
                  T: np.ndarray, agreement: float, note: str) -> Candidate:
        """Pre-filters, then verification (skipped when a pre-filter fails)."""
        mask = inlier_labels(corr, T, self.config.nsm.inlier_threshold)
        prefilter = rules.prefilter(mask, agreement, self.rules)
        if prefilter:
            v = Verification(0.0, False, f'pre-filter: {prefilter}', {}, 0.0)
        else:
            v = verify(src, tgt, T, self.verify_params)
        return Candidate(T, corr, mask, agreement, note, v, prefilter)

    def _icp(self, src: CloudFeatures, tgt: CloudFeatures,
             T: np.ndarray) -> tuple[np.ndarray, str]:
        return self._icp_far(src, tgt, T)[:2]

    def _icp_far(self, src: CloudFeatures, tgt: CloudFeatures,
                 T: np.ndarray) -> tuple[np.ndarray, str, np.ndarray | None]:
        return icp_within_correction(src.icp, tgt.icp, T, self.config.refine)

    def _result(self, best: Attempt, attempts: list[Attempt], rivals: list[Candidate],
                timings: dict, doubt: Attempt | None = None, contested: bool = False,
                gap: float | None = None, capped: str = '') -> RegistrationResult:
        """The result of the chosen attempt with decide's verdict. doubt: the wider search
        that checked the chosen pose; contested: it must beat its rivals even when sure; gap:
        its score_gap when the caller has it (computed here otherwise); capped: what the
        wall-clock cap left out, appended to the message."""
        timings = dict(timings, total=sum(timings.values()))
        names = tuple(a.name for a in attempts)
        trail = f' [{",".join(names[1:])}]' if len(names) > 1 else ''
        constraint = min(best.src.constraint, best.tgt.constraint)
        cand = best.chosen
        verdict = decide(cand, rivals, self.rules, constraint=constraint, contested=contested,
                         doubt=doubt, why=best.why or next(
                             (a.why for a in attempts if a.why), 'no estimate'))
        if cand is None:
            corr = best.corr if best.corr is not None else np.zeros((0, 6), np.float32)
            return RegistrationResult(np.eye(4), False,
                                      f'{self.method}{trail}: {verdict.text}{capped}',
                                      corr, np.zeros(len(corr), bool), 0.0, constraint,
                                      self.method, timings, attempts=names)
        v, eff = cand.verification, self.config.effort
        others = rules.distinct_from(cand, rivals, self.rules)
        conf_gap, alternatives = None, ()
        if gap is None:
            gap = self._score_gap(best)
        if others:
            conf_gap = v.confidence - max(c.verification.confidence for c in others)
        if eff.top_k > 1:
            pool = ([cand] if verdict.accepted else []) + sorted(
                (c for c in others if c.accepted), key=rules.confidence, reverse=True)
            alternatives = tuple(Hypothesis(c.transform, int(c.mask.sum()), c.verification)
                                 for c in pool[:eff.top_k])
        return RegistrationResult(cand.transform, verdict.accepted,
                                  f'{self.method}+{cand.note}{trail}: {verdict.text}{capped}',
                                  cand.corr, cand.mask, cand.agreement, constraint, self.method,
                                  timings, v, gap, conf_gap, alternatives, names)
