#!/usr/bin/env python3
"""Which runner-up hypotheses of a sure pose are rivals: the mode test behind the contested check.

    python -m benchmarks.rival_modes [--profiles indoor,outdoor]
                                     [--splits test,fresh,calib,calib_extra]

For every pair accepted sure (confidence >= effort.sure_confidence) on the first attempt: the
best hypothesis distinct from the pose (further than the success thresholds), how far it is
and how many of its FPFH inliers are the pose's or its estimate's (hypotheses.same_mode), the
score gap to it (the contested check before session 10) and to the best hypothesis of another
mode (now). The table counts the pairs each gap makes contested.
"""

from __future__ import annotations

import argparse

import numpy as np

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.geometry import inlier_labels, pose_errors
from gpinet_ros.core.hypotheses import distinct_mask, score_gap
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning.verification_sets import is_correct, labelled_pairs


def run(profile: str, splits: list[str]) -> list[tuple]:
    reg = Registrator(profile_config(profile))
    eff, thr = reg.config.effort, reg.config.nsm.inlier_threshold
    rows = []
    print(f'{profile}:')
    for split in splits:
        for pair in labelled_pairs(profile, split):
            src, tgt = reg.features(pair.src), reg.features(pair.tgt)
            first = reg._attempt('first', src, tgt, reg.config.correspondences.mutual,
                                 reg.config.nsm, reg.scorer)
            if not first.ok or first.chosen.verification.confidence < eff.sure_confidence:
                continue
            est, cand = first.estimate, first.chosen
            T, mode = cand.transform, cand.mode
            # by pose: every distinct hypothesis counts (same_mode_share 0); by mode: not those
            # resting on the chosen pose's inliers
            old = score_gap(est, first.corr, T, mode, eff.distinct_deg, eff.distinct_m, 0.0, thr)
            new = score_gap(est, first.corr, T, mode, eff.distinct_deg, eff.distinct_m,
                            eff.same_mode_share, thr)
            apart = (est.support > 0) & distinct_mask(est.hypotheses, T, eff.distinct_deg,
                                                      eff.distinct_m)
            near = ''
            if apart.any():
                i = np.flatnonzero(apart)[np.argmax(est.support[apart])]
                own = inlier_labels(first.corr, est.hypotheses[i], thr)
                d_rot, d_trans = pose_errors(est.hypotheses[i], T)
                near = (f'best distinct {d_rot:5.1f} deg {d_trans:4.2f} m, '
                        f'{int((own & mode).sum())} of its {int(own.sum())} inliers shared')
            ok = pair.T_target_source is not None and is_correct(
                T, pair.T_target_source, eff.distinct_deg, eff.distinct_m)
            rows.append((old, new))
            print(f'  {split + "/" + pair.name:34s} conf {cand.verification.confidence:.3f} '
                  f'{"correct" if ok else "WRONG  "} gap by pose {old:.3f} by mode {new:.3f}  '
                  f'{near}', flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--profiles', default='indoor,outdoor')
    p.add_argument('--splits', default='test,fresh,calib,calib_extra')
    args = p.parse_args()
    table = []
    for profile in args.profiles.split(','):
        rows = run(profile, args.splits.split(','))
        gap = profile_config(profile).effort.rival_gap
        table.append(f'| {profile} | {len(rows)} | {sum(o < 0.25 for o, _ in rows)} | {gap} | '
                     f'{sum(n < gap for _, n in rows)} |')
    print('\n| profile | sure first-attempt pairs | contested by pose (gap < 0.25) | rival_gap | '
          'contested by mode |\n|---|---|---|---|---|')
    print('\n'.join(table))


if __name__ == '__main__':
    main()
