#!/usr/bin/env python3
"""GPI-Net weights against the network-free NSM on a cached synthetic split, same samples.

    python -m benchmarks.compare_on_cache --weights weights/gpinet_indoor.pt \
        --cache cache/indoor/val [--num-correspondences 1000] [--max-samples 128]

Both run the same pipeline (NMS seeds, two-stage NSM, IRLS refinement, no ICP) on the same
correspondences (no augmentation); prints RR, RE, TE, IP, IR, F1 per method as a table.
"""

import argparse
import dataclasses
from pathlib import Path
import sys

from gpinet_ros.core.config import profile_config
from gpinet_ros.learning.data import CorrespondenceDataset
from gpinet_ros.core.profiles import DEFAULT_PROFILE, success_thresholds
from gpinet_ros.evaluation.metrics import pair_metrics, summarize
from gpinet_ros.core.model.weights import load_weights
from gpinet_ros.core.pipeline import estimate_pose


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--weights', required=True)
    p.add_argument('--cache', required=True, help='a split folder, e.g. cache/outdoor/val')
    p.add_argument('--num-correspondences', type=int, default=1000)
    p.add_argument('--max-samples', type=int, default=128)
    p.add_argument('--threads', type=int, default=1, help='torch threads (accuracy only)')
    args = p.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    model = load_weights(args.weights)
    profile = model.weights_meta.get('profile', DEFAULT_PROFILE)
    nsm = dataclasses.replace(profile_config(profile).nsm,
                              inlier_threshold=model.config.inlier_threshold,
                              sigma_d=model.config.sigma_d)
    re_max, te_max = success_thresholds(profile)
    data = CorrespondenceDataset(args.cache, args.num_correspondences, augment=False)
    n = min(len(data), args.max_samples)
    print(f'{profile}: {n} samples of {args.cache}, N = {args.num_correspondences}')
    print('| method | RR | RE deg | TE m | IP | IR | F1 |\n|---|---|---|---|---|---|---|')
    methods = (('GPI-Net ' + Path(args.weights).name, model), ('network-free NSM', None))
    for name, scorer in methods:
        rows, times = [], []
        for i in range(n):
            item = {k: v.numpy() for k, v in data[i].items()}
            est = estimate_pose(item['corr'], nsm, scorer=scorer)
            rows.append(pair_metrics(est.transform, item['T'].astype(float), est.inlier_mask,
                                     item['labels'] > 0.5, re_max, te_max))
            times.append(0.0)
        s = summarize(rows, times)
        print(f'| {name} | {s["RR"]:.3f} | {s["RE"]:.2f} | {s["TE"]:.3f} | {s["IP"]:.3f} | '
              f'{s["IR"]:.3f} | {s["F1"]:.3f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
