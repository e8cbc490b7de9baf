#!/usr/bin/env python3
"""GPI-Net's two roles in the NSM, taken apart: seed scores and consensus sets, at inference.

    gpinet-make-data --profile outdoor --out cache/outdoor/hard_tune --num-pairs 192 \
        --split hard --seed 1                                   # a tuning split (other seed)
    python -m studies.gpinet_seed_variants.gpinet_seed_variants \
        --weights weights/gpinet_outdoor.pt --cache cache/outdoor/hard_tune \
        --all-variants                                           # choose here
    python -m studies.gpinet_seed_variants.gpinet_seed_variants \
        --weights weights/gpinet_outdoor.pt --variant net/compatibility \
        --variant blend/compatibility           # then judge the chosen on the fixed hard
                                                # split and the real sets

GPI-Net (paper, shipped) seeds the NSM with its inlier probabilities and grows each seed's
consensus set in its learned feature space. The variants swap either part for the network-free
one: seeds from the spectral scores, from the geometric mean of both ('blend') or from the
best of both ranks ('union': about half the seeds each), consensus
sets from the spatial compatibility ('compatibility'). The weights are not changed. Same
correspondences and pipeline as learning.evaluate_hard (NMS seeds, two-stage NSM, IRLS, no ICP).
"""

from __future__ import annotations

import argparse
import sys

SEEDS = ('net', 'spectral', 'blend', 'union')
SETS = ('features', 'compatibility')


def _rank_share(x):
    """(B, N) -> each entry's rank share in its row, 1 for the best, 1/N for the worst: the
    top-S of the maximum of two such scores are (about) the top S/2 of each."""
    import torch

    steps = torch.arange(1, x.shape[1] + 1, dtype=x.dtype, device=x.device).expand_as(x)
    return torch.empty_like(x).scatter_(1, x.argsort(dim=1), steps) / x.shape[1]


class Variant:
    """A scorer for pipeline.estimate_pose: GPI-Net with either role swapped."""

    def __init__(self, net, seeds: str, sets: str) -> None:
        self.net, self.config, self.seeds, self.sets = net, net.config, seeds, sets

    def score(self, corr, m_sc=None, sigma_d=None):
        import torch

        from gpinet_ros.core.nsm import spectral_scores

        prob, feats, sigma = self.net.score(corr, m_sc, sigma_d)
        scores = prob
        if self.seeds != 'net':
            spec = spectral_scores(m_sc, relative=True)
            scores = {'spectral': spec, 'blend': (prob * spec).sqrt(),
                      'union': torch.maximum(_rank_share(prob), _rank_share(spec))}[self.seeds]
        return scores, (feats if self.sets == 'features' else None), sigma


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--weights', default='weights/gpinet_outdoor.pt')
    p.add_argument('--profile', default='outdoor', choices=('indoor', 'outdoor'))
    p.add_argument('--cache', help='a cached split: only it, no real sets (default: '
                   'cache/<profile>/hard and the real sets, as evaluate_hard)')
    p.add_argument('--variant', action='append', default=[], help='SEEDS/SETS, repeatable')
    p.add_argument('--all-variants', action='store_true')
    p.add_argument('--max-samples', type=int, default=192)
    args = p.parse_args()
    import torch

    from gpinet_ros.core.model.weights import load_weights
    from gpinet_ros.learning import evaluate_hard

    torch.set_num_threads(1)
    net = load_weights(args.weights)
    names = [f'{s}/{c}' for s in SEEDS for c in SETS] if args.all_variants else args.variant
    scorers = {'nsm': None, 'gpinet': net}
    for name in names:
        seeds, sets = name.split('/')
        if seeds not in SEEDS or sets not in SETS:
            p.error(f'--variant {name}: SEEDS in {SEEDS}, SETS in {SETS}')
        if (seeds, sets) != ('net', 'features'):            # that one is GPI-Net itself
            scorers[name] = Variant(net, seeds, sets)
    report = evaluate_hard.evaluate(args.profile, scorers,
                                    args.cache or f'cache/{args.profile}/hard',
                                    args.max_samples, real=args.cache is None)
    lines = evaluate_hard.markdown(report)
    for name in scorers:
        if name != 'nsm':
            lines += ['', f'Targets for {name}:'] + evaluate_hard.verdict(report, name)
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main())
