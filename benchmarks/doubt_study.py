#!/usr/bin/env python3
"""What the doubt step's wider search finds for every pose it doubts (effort.doubt_unsure).

    python -m benchmarks.doubt_study [--profiles indoor,outdoor]
                                     [--splits calib,calib_extra,fresh,test]

One row per pair whose accepted pose was doubted: the decision and its correctness, the
pose's confidence, then the wider search (effort.keypoints, effort.max_seeds): its chosen
pose (confidence, same or distinct, correct or not) and how many of its hypotheses lie within
effort.distinct_deg / distinct_m of the doubted pose ('near': 0 means the pose is not
reproduced and is rejected). The other pairs are counted, not listed.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.hypotheses import distinct, distinct_mask
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning.verification_sets import is_correct, labelled_pairs


class _Recording(Registrator):
    """Keeps the last escalated attempt (the doubt's, when the doubt ran)."""

    def _escalate(self, step, src, tgt):
        self.last = super()._escalate(step, src, tgt)
        return self.last


def study(profile: str, split: str) -> tuple[list[str], Counter]:
    reg = _Recording(profile_config(profile))
    eff = reg.config.effort
    rows, counts = [], Counter()
    for pair in labelled_pairs(profile, split):
        src, tgt = reg.features(pair.src), reg.features(pair.tgt)
        reg.last = None
        res = reg.register_features(src, tgt)
        ok = is_correct(res.transform, pair.T_target_source, eff.distinct_deg, eff.distinct_m)
        kind = 'positive' if pair.T_target_source is not None else 'no overlap'
        counts[f'{kind}, {"accepted" if res.success else "rejected"}'
               + ('' if pair.T_target_source is None else f' {"correct" if ok else "wrong"}')] += 1
        doubt = reg.last if 'doubt_keypoints' in res.timings_ms else None
        if doubt is None or doubt.estimate is None:
            continue
        near = int((~distinct_mask(doubt.estimate.hypotheses, res.transform, eff.distinct_deg,
                                   eff.distinct_m)).sum())
        found, about = doubt.chosen, 'none'
        if found is not None:
            apart = distinct(found.transform, res.transform, eff.distinct_deg, eff.distinct_m)
            right = is_correct(found.transform, pair.T_target_source, eff.distinct_deg,
                               eff.distinct_m)
            about = (f'{found.verification.confidence:.3f} {"distinct" if apart else "same"} '
                     f'{"correct" if right else "wrong"}')
        if pair.T_target_source is None:          # only a rejection is right
            verdict = 'accepted (WRONG)' if res.success else 'rejected (right)'
        else:
            verdict = (f'{"accepted" if res.success else "rejected"} '
                       f'{"correct" if ok else "WRONG"}')
        rows.append(f'| {split} | {pair.name} | {kind} | {verdict} | '
                    f'{res.verification.confidence:.3f} | '
                    f'{about} | {near} of {len(doubt.estimate.hypotheses)} | '
                    f'{res.message.split(": ", 1)[-1][:60]} |')
    return rows, counts


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--profiles', default='indoor,outdoor')
    p.add_argument('--splits', default='calib,calib_extra,fresh,test')
    args = p.parse_args()
    for profile in args.profiles.split(','):
        print(f'\n## {profile}\n')
        print('| split | pair | kind | decision | confidence | wider search: chosen pose '
              '(confidence, vs the doubted pose, truth) | its hypotheses near the pose | '
              'message |')
        print('|---|---|---|---|---|---|---|---|')
        totals = {}
        for split in args.splits.split(','):
            rows, counts = study(profile, split)
            print('\n'.join(rows), flush=True)
            totals[split] = counts
        for split, counts in totals.items():
            print(f'\n{profile} {split}: ' + ', '.join(f'{k} {v}' for k, v in sorted(
                counts.items())))
    return 0


if __name__ == '__main__':
    sys.exit(main())
