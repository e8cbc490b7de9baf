#!/usr/bin/env python3
"""Per-stage time of the registration pipeline on a KITTI scan pair and a 3DMatch pair.

    python -m benchmarks.bench_pipeline [--repeat 7] [--method nsm|gpinet] [--set k=v ...]

The KITTI row is the odometry case: the target's features are reused from the previous
pair, so the front end (voxel -> correspondences) is computed for one scan per pair.
Prints a table of medians (ms) and the pose errors against ground truth / reference.
"""

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from gpinet_ros.core.config import load_config, parse_override
from gpinet_ros.core.io import read_points
from gpinet_ros.core.pipeline import Registrator

REPO = Path(__file__).resolve().parents[1]


def _cases():
    d = REPO / 'data'
    T = np.loadtxt(d / '3dmatch_redkitchen' / 'gt_0_4.log', skiprows=1)
    yield ('3DMatch 4->0', 'indoor', read_points(d / '3dmatch_redkitchen' / 'cloud_bin_4.ply'),
           read_points(d / '3dmatch_redkitchen' / 'cloud_bin_0.ply'), T)
    ref = json.loads((d / 'kitti_clip' / 'reference_poses.json').read_text())['pairs']
    yield ('KITTI 1->0', 'outdoor', read_points(d / 'kitti_clip' / 'velodyne' / '000001.bin'),
           read_points(d / 'kitti_clip' / 'velodyne' / '000000.bin'), np.array(ref['1_to_0']))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--repeat', type=int, default=7)
    p.add_argument('--method', default='nsm', choices=('nsm', 'gpinet'))
    p.add_argument('--set', action='append', default=[])
    args = p.parse_args()
    overrides = dict(parse_override(s) for s in args.set)
    overrides['estimator.method'] = args.method
    stages = ('preprocess', 'normals', 'fpfh', 'match', 'front_end', 'estimate', 'icp', 'total',
              'untimed %')
    print(f'# {platform.processor() or platform.machine()}, {__import__("os").cpu_count()} cores,'
          f' method {args.method}, median of {args.repeat} runs, ms')
    print(f'| pair | {" | ".join(stages)} | RE deg | TE cm |')
    print('|' + '---|' * (len(stages) + 3))
    for name, profile, src, tgt, T_gt in _cases():
        reg = Registrator(load_config(profile, overrides))
        tgt_f = reg.features(tgt)                      # reused, as in odometry
        rows = {s: [] for s in stages}
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            src_f = reg.features(src)
            res = reg.register_features(src_f, tgt_f)
            total = 1e3 * (time.perf_counter() - t0)
            t = res.timings_ms
            for s in ('preprocess', 'normals', 'fpfh'):
                rows[s].append(t[f'src_{s}'])
            rows['match'].append(t['match'])
            rows['front_end'].append(sum(t[f'src_{s}'] for s in ('preprocess', 'normals', 'fpfh'))
                                     + t['match'])
            rows['estimate'].append(t['estimate'])
            rows['icp'].append(t['icp'])
            rows['total'].append(total)
            # the part of the call no stage reports (result assembly, Python overhead): the
            # stages must cover most of it, or a stage is missing from the timings
            covered = t['total'] - sum(v for k, v in t.items() if k.startswith('tgt_'))
            rows['untimed %'].append(100.0 * (1.0 - covered / total))
        re, te = res.errors(T_gt)
        cells = ' | '.join(f'{statistics.median(rows[s]):.0f}' for s in stages)
        print(f'| {name} ({len(res.correspondences)} corr) | {cells} | {re:.2f} | '
              f'{100 * te:.1f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
