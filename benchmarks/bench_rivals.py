#!/usr/bin/env python3
"""What the rival check costs: pairs whose first attempt verifies, with and without it.

    python -m benchmarks.bench_rivals [--profiles indoor,outdoor] [--splits test,fresh]

An accepted pose is checked against its runner-up hypotheses when it is unsure (confidence
under effort.sure_confidence) or contested (sure, but a hypothesis of another mode has nearly
its FPFH support: score_gap < effort.rival_gap). Per pair: the decision, the confidence, the
score gap, the time of the rival check (timings 'rivals') and of the first attempt (match,
estimate, ICP, verification). The table counts the pairs that verified on the first attempt
and what the check added to them.
"""

from __future__ import annotations

import argparse

import numpy as np

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning.verification_sets import labelled_pairs

FIRST = ('match', 'estimate', 'icp', 'verify')


def run(profile: str, splits: list[str]) -> dict:
    reg = Registrator(profile_config(profile))
    sure = reg.config.effort.sure_confidence
    firsts, contested, unsure = [], [], []
    for split in splits:
        for pair in labelled_pairs(profile, split):
            res = reg.register_features(reg.features(pair.src), reg.features(pair.tgt))
            t = res.timings_ms
            first, rivals = sum(t.get(k, 0.0) for k in FIRST), t.get('rivals', 0.0)
            print(f'  {pair.name:30s} {"acc" if res.success else "rej"} conf '
                  f'{res.confidence_score:.3f} gap {res.score_gap:.3f} rivals {rivals:7.1f} ms '
                  f'first attempt {first:6.1f} ms  {",".join(res.attempts)}', flush=True)
            if res.attempts != ('first',) or res.verification is None:
                continue
            firsts.append(first)
            if rivals > 0:
                (unsure if res.confidence_score < sure else contested).append(rivals)
    med = (lambda x: f'{np.median(x):.0f} / {np.max(x):.0f}' if x else '-')
    return {'first-attempt pairs': len(firsts),
            'first attempt ms, median': f'{np.median(firsts):.0f}' if firsts else '-',
            'contested (sure) pairs': len(contested),
            'rival check ms, median / max': med(contested),
            'unsure pairs': len(unsure), 'unsure rival check ms, median / max': med(unsure)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--profiles', default='indoor,outdoor')
    p.add_argument('--splits', default='test,fresh')
    args = p.parse_args()
    rows = {}
    for profile in args.profiles.split(','):
        print(f'{profile}:')
        rows[profile] = run(profile, args.splits.split(','))
    keys = list(next(iter(rows.values())))
    print('\n| profile | ' + ' | '.join(keys) + ' |')
    print('|---' * (len(keys) + 1) + '|')
    for profile, row in rows.items():
        print(f'| {profile} | ' + ' | '.join(str(row[k]) for k in keys) + ' |')


if __name__ == '__main__':
    main()
