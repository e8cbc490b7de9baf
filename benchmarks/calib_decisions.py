#!/usr/bin/env python3
"""The evidence for the decision rules' thresholds, on the calibration pairs only.

    python -m benchmarks.calib_decisions [--profiles indoor,outdoor]
                                         [--splits calib,calib_extra] [--json results/X.json]

For every pair of the calibration splits (gpinet_ros.learning.verification_sets 'calib' and
'calib_extra'; never 'test' or 'fresh') the full pipeline runs (Registrator.register_features)
and the chosen pose is recorded with the numbers the decision rules read:

- the degeneracy test: constraint (core/degeneracy.py) and the slide test at the chosen pose
  (ICP restarted off along the weak motions: the share of the offset left), and, for the
  positives, verification_sets.observable (from the truth);
- the ambiguity test: the best distinct rival's confidence and raw measurements (the rivals
  are refined and verified for every pair here, not only for the unsure ones).

Besides the pipeline's pose, every pose the verifier is fitted on (verification_sets.candidates:
NSM hypotheses, truth, perturbed truth, each after ICP) of a pair under acceptance.min_constraint
is put through the slide test too: the wrong poses that the confidence would accept and only the
degeneracy test can stop.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from gpinet_ros.core.config import profile_config, with_overrides
from gpinet_ros.core.decision import Candidate, decide, decision_params
from gpinet_ros.core.degeneracy import slide_params, slide_test, weak_motions
from gpinet_ros.core.geometry import (axis_angle_matrix, invert, make_transform, pose_errors,
                                      transform_points)
from gpinet_ros.core.hypotheses import distinct
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.verification import (degeneracy, refusals, Verification,
                                          verify_params)
from gpinet_ros.learning.verification_sets import (candidates, is_correct, labelled_pairs,
                                                   observable)


class Recorder(Registrator):
    """The pipeline, unchanged, that keeps the chosen candidate and its rivals."""

    def _result(self, best, attempts, rivals, timings, *args, **kwargs):
        self.last = (best, rivals)
        if not rivals and best.estimate is not None and best.chosen is not None:
            self.last = (best, self._rivals(best, self.config.effort.rivals))
        return super()._result(best, attempts, rivals, timings, *args, **kwargs)


def facing(points: np.ndarray, normals: np.ndarray, kind: str, motion: np.ndarray,
           min_cos: float = 0.5) -> np.ndarray:
    """(M,) bool: points whose normal has a component of at least min_cos along their own
    displacement under the motion (translation along `motion`, or rotation about the axis
    `motion` through the points' centroid; points within half the RMS arm of the axis move
    too little to count). Only these constrain the motion: normal noise on surfaces
    parallel to it adds a floor to constraint_score's smallest eigenvalue (about 0.003 per
    point at the indoor voxels), no facing point."""
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    if kind == 'translation':
        return np.abs(n @ motion) >= min_cos
    r = points - points.mean(axis=0)
    v = np.cross(motion, r)
    arm = np.sqrt(np.einsum('ij,ij->i', v, v))
    rms = float(np.sqrt(np.mean(arm ** 2))) if len(arm) else 0.0
    moving = arm >= 0.5 * rms
    out = np.zeros(len(points), bool)
    out[moving] = (np.abs(np.einsum('ij,ij->i', n[moving], v[moving])) / arm[moving]
                   >= min_cos)
    return out


def weakest_support(points: np.ndarray, normals: np.ndarray,
                    min_cos: float = 0.5) -> tuple[int, str]:
    """(number of points facing the weakest motion, which motion) over both blocks of
    constraint_score: the smaller count of the weakest translation and the weakest rotation
    (weak_motions), each counted by `facing`. 0 for < 10 points."""
    best, which = None, ''
    for kind, _, motion in weak_motions(points, normals):
        k = int(facing(points, normals, kind, motion, min_cos).sum())
        if best is None or k < best:
            best, which = k, kind
    return (best or 0), which


RAW = ('overlap_src', 'overlap_tgt', 'tight_share', 'structure_tight_share', 'matched',
       'free_space_violation', 'normal_agreement')


def _slide(reg, src, tgt, T):
    left, which = slide_test(src, tgt, T, slide_params(reg.config))
    return round(left, 4), which


def _support(reg, src, tgt, T):
    """Facing points of the weakest motion (core/degeneracy.weakest_support): of each whole
    cloud, and of the part of each cloud that has a partner in the other under T (the
    overlap, acceptance.overlap_radius); the smaller of both clouds, and which cloud."""
    radius = reg.config.acceptance.overlap_radius
    out = {}
    whole = [weakest_support(f.points, f.normals) for f in (src, tgt)]
    out['support_whole'] = min(k for k, _ in whole)
    part = []
    for f, g, M in ((src, tgt, T), (tgt, src, invert(T))):
        _, sq = g.icp.tree.batch_knn_search(np.ascontiguousarray(transform_points(M, f.points)),
                                            1, num_threads=g.icp.num_threads)
        close = np.sqrt(np.maximum(sq[:, 0], 0)) < radius
        part.append(weakest_support(f.points[close], f.normals[close])[0])
    out['support_overlap'] = min(part)
    out['support_overlap_side'] = 'source' if part[0] <= part[1] else 'target'
    return out


def run(profile: str, splits: list[str], log) -> list[dict]:
    # the pipeline as it decided before the slide test (the constraint score alone vetoes);
    # the slide test and the support counts are measured beside it
    reg = Recorder(with_overrides(profile_config(profile), {'acceptance.max_slide': 0.0}))
    eff, acc = reg.config.effort, reg.config.acceptance
    rng = np.random.default_rng(5)
    rows = []
    for split in splits:
        for pair in labelled_pairs(profile, split):
            t0 = time.perf_counter()
            src, tgt = reg.features(pair.src), reg.features(pair.tgt)
            res = reg.register_features(src, tgt)
            best, rivals = reg.last
            T_true = pair.T_target_source
            ok = is_correct(res.transform, T_true, eff.distinct_deg, eff.distinct_m)
            row = dict(split=split, pair=pair.name, category=pair.category,
                       positive=T_true is not None, correct=ok, success=res.success,
                       message=res.message, confidence=res.confidence_score,
                       constraint_src=round(src.constraint, 4),
                       constraint_tgt=round(tgt.constraint, 4))
            if T_true is not None:
                seen, worst = observable(reg, src, tgt, T_true)
                row.update(observable=seen, observable_worst=round(worst, 4))
                row['truth'] = _support(reg, src, tgt, T_true)
            cand = best.chosen
            if cand is not None and cand.verification.measurements:
                row['measurements'] = cand.verification.measurements
                row.update(_support(reg, src, tgt, cand.transform))
                if min(src.constraint, tgt.constraint) < acc.min_constraint:
                    row['slide_left'], row['slide_motion'] = _slide(reg, src, tgt,
                                                                    cand.transform)
                others = [c for c in rivals if distinct(c.transform, cand.transform,
                                                        eff.distinct_deg, eff.distinct_m)
                          and c.verification.measurements]
                row['rivals'] = [dict(
                    confidence=c.verification.confidence, accepted=c.accepted,
                    correct=is_correct(c.transform, T_true, eff.distinct_deg, eff.distinct_m),
                    apart=[round(x, 3) for x in pose_errors(c.transform, cand.transform)],
                    reason=c.verification.reason[:80],
                    **{k: c.verification.measurements.get(k) for k in RAW})
                    for c in others]
            if min(src.constraint, tgt.constraint) < acc.min_constraint:
                judged = []
                for c in candidates(reg, pair, rng, features=(src, tgt)):
                    if c.confidence >= acc.min_confidence:
                        left, which = _slide(reg, src, tgt, c.transform)
                        judged.append(dict(source=c.source, correct=c.correct,
                                           confidence=c.confidence, slide_left=left,
                                           slide_motion=which,
                                           **_support(reg, src, tgt, c.transform)))
                row['low_constraint_poses'] = judged
            rows.append(row)
            riv = row.get('rivals') or []
            top = max(riv, key=lambda r: r['confidence']) if riv else None
            log(f'  {split:11s} {pair.name:26s} {"acc" if res.success else "rej"} '
                f'{"correct" if ok else "wrong  "} conf {res.confidence_score:.3f} '
                f'constr {min(src.constraint, tgt.constraint):.3f} '
                f'slide {row.get("slide_left", float("nan")):.2f} '
                f'support {row.get("support_whole", -1)}/{row.get("support_overlap", -1)} '
                f'{"obs" if row.get("observable", True) else "UNOBS"} '
                f'rival {top["confidence"] if top else float("nan"):.3f}'
                f'{" (correct)" if top and top["correct"] else ""} '
                f'{time.perf_counter() - t0:5.1f} s  {res.message[:70]}')
    return rows


def _pose(apart) -> np.ndarray:
    """A pose `apart` = (degrees, metres) from the identity, as recorded for a rival."""
    return make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(apart[0])),
                          np.array([apart[1], 0.0, 0.0]))


def _candidate(T: np.ndarray, v: Verification) -> Candidate:
    return Candidate(T, np.zeros((0, 6), np.float32), np.zeros(0, bool), 1.0, 'icp', v, '')


def _passes_new(row: dict, cfg, tight: bool = True, slide: bool = True) -> tuple[bool, str]:
    """The decision on one recorded row (the chosen pose), by the pipeline's own rules
    (verification.degeneracy / refusals, decision.decide) on the recorded numbers: under
    min_constraint the slide test (slide False: the constraint score alone vetoes, the rule
    before), and (tight) a rival within the ambiguity margin counts only when it fits about as
    tightly (tight False: confidence alone). Returns (accepted, the rule that refused)."""
    vp = verify_params(cfg)
    m = row.get('measurements')
    if not m:
        return False, 'confidence'
    moved = (row['slide_left'], row.get('slide_motion', '')) if (
        slide and 'slide_left' in row) else None
    kinds = {k for k, _ in refusals(row['confidence'], m, vp,
                                    degeneracy(m['constraint'], vp, moved))}
    for kind in ('confidence', 'free space', 'degenerate'):
        if kind in kinds:
            return False, kind
    chosen = _candidate(np.eye(4), Verification(row['confidence'], True, '', m))
    rivals = [_candidate(_pose(r['apart']), Verification(
        r['confidence'], r['accepted'], '', {k: r[k] for k in ('tight_share', 'matched')}))
        for r in row.get('rivals', [])]
    params = decision_params(cfg)
    if not tight:
        params = dataclasses.replace(params, ambiguity_tight_z=math.inf)
    verdict = decide(chosen, rivals, params, constraint=m['constraint'])
    return verdict.accepted, ('' if verdict.accepted else verdict.rule)


def _z(r: dict, m: dict) -> float:
    """Standard errors by which the rival's tight_share is below the chosen pose's."""
    from gpinet_ros.core.verification import tightness_gap

    gap, se = tightness_gap(r, m)
    return gap / max(se, 1e-12)


def summarize(profile: str, rows: list[dict], out) -> None:
    """The evidence for acceptance.max_slide and the ambiguity rule, and the decisions of the
    old and the new rules on the chosen pose of each pair (recomputed from the recorded
    numbers for every rule, whichever rule the recording pipeline ran)."""
    cfg = profile_config(profile)
    acc, eff = cfg.acceptance, cfg.effort
    out(f'## {profile}: {len(rows)} pairs ({sum(r["positive"] for r in rows)} with overlap)')
    out(f'### slide test of every pose under min_constraint {acc.min_constraint} with '
        f'confidence >= {acc.min_confidence} (the chosen pose and verification_sets.'
        'candidates); share of the offset ICP leaves')
    groups = {'correct, observable': [], 'correct, unobservable': [], 'wrong': []}
    for r in rows:
        for c in r.get('low_constraint_poses', []):
            key = ('wrong' if not c['correct'] else 'correct, observable'
                   if r.get('observable', True) else 'correct, unobservable')
            groups[key].append((c['slide_left'], f'{r["pair"]} {c["source"]}'))
    for key, vals in groups.items():
        vals.sort()
        out(f'- {key} ({len(vals)} poses): '
            + ', '.join(f'{v:.3f}' for v, _ in vals))
        if vals:
            out(f'  smallest {vals[0][0]:.3f} ({vals[0][1]}), largest {vals[-1][0]:.3f} '
                f'({vals[-1][1]})')
    out(f'### ambiguity: chosen poses under sure_confidence {eff.sure_confidence} that pass '
        f'the other tests, rivals within ambiguity_margin {eff.ambiguity_margin}; z = '
        'standard errors by which the rival is looser (tight_share)')
    for r in rows:
        m = r.get('measurements')
        ok, why = _passes_new(dict(r, rivals=[]), cfg)
        if not ok or r['confidence'] >= eff.sure_confidence:
            continue
        close = [c for c in r.get('rivals', [])
                 if c['confidence'] > r['confidence'] - eff.ambiguity_margin]
        text = '; '.join(f'rival {"correct" if c["correct"] else "wrong"} conf '
                         f'{c["confidence"]:.3f} tight {c["tight_share"]:.3f} z '
                         f'{_z(c, m):+.1f}' for c in close) or 'no rival within the margin'
        out(f'- {r["pair"]}: {"correct" if r["correct"] else "wrong"} conf '
            f'{r["confidence"]:.3f} tight {m["tight_share"]:.3f}: {text} -> margin: '
            f'{"accepted" if _passes_new(r, cfg, tight=False)[0] else "ambiguous"}, with '
            f'tightness: {"accepted" if _passes_new(r, cfg)[0] else "ambiguous"}')
    out('### decisions on these pairs (the chosen pose of each pair)')
    out('| rule | accepted correct | accepted wrong | rejected correct (unobservable) |')
    out('|---|---|---|---|')
    rules = (('before: constraint veto, confidence margin',
              lambda r: _passes_new(r, cfg, tight=False, slide=False)[0]),
             ('slide test, confidence margin',
              lambda r: _passes_new(r, cfg, tight=False)[0]),
             (f'new: slide test, margin and tightness (z {eff.ambiguity_tight_z:g})',
              lambda r: _passes_new(r, cfg)[0]))
    for name, accepts in rules:
        acc_ok = sum(accepts(r) and r['correct'] for r in rows)
        acc_bad = sum(accepts(r) and not r['correct'] for r in rows)
        rej = [r for r in rows if r['correct'] and not accepts(r)]
        unobs = sum(not r.get('observable', True) for r in rej)
        out(f'| {name} | {acc_ok} | {acc_bad} | {len(rej)} ({unobs}) |')
    for r in rows:
        old = _passes_new(r, cfg, tight=False, slide=False)
        margin, new = _passes_new(r, cfg, tight=False), _passes_new(r, cfg)
        if margin[0] != old[0] or new[0] != old[0] or (new[0] and not r['correct']):
            out(f'- {r["pair"]} ({"correct" if r["correct"] else "wrong"}'
                f'{"" if r.get("observable", True) else ", unobservable"}): before '
                f'{"accepted" if old[0] else "rejected (" + old[1] + ")"}, slide test '
                f'{"accepted" if margin[0] else "rejected (" + margin[1] + ")"}, new '
                f'{"accepted" if new[0] else "rejected (" + new[1] + ")"}')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    p.add_argument('--profiles', default='indoor,outdoor')
    p.add_argument('--splits', default='calib,calib_extra')
    p.add_argument('--json', default='results/calib_decisions.json',
                   help='the recorded rows; with --summary, read instead of run')
    p.add_argument('--summary', action='store_true',
                   help='only summarise the rows of --json (no registration)')
    args = p.parse_args(argv)
    if args.summary:
        with open(args.json) as f:
            out = json.load(f)
    else:
        out = {}
        for profile in args.profiles.split(','):
            print(f'{profile}:', file=sys.stderr)
            out[profile] = run(profile, args.splits.split(','),
                               lambda m: print(m, file=sys.stderr, flush=True))
        if args.json:
            with open(args.json, 'w') as f:
                json.dump(out, f, indent=0, default=float)
    for profile in args.profiles.split(','):
        if profile in out:
            summarize(profile, out[profile], print)
    return 0


if __name__ == '__main__':
    sys.exit(main())
