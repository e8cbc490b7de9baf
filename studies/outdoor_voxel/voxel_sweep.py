"""Outdoor front-end settings on the KITTI clip: true inliers, success and cost per setting.

    python -m studies.outdoor_voxel.voxel_sweep [--set NAME=VALUE[,NAME=VALUE...]] ...

Each setting (default: the outdoor profile and a few voxel sizes) registers every pair of the
clip 1 to 4 scans apart (5 + 4 + 3 + 2 pairs; the car moves about 0.7 m per scan). "inliers" =
correspondences within the inlier threshold under the reference pose (min-max over the pairs
of a gap), "ok" = accepted and within 1 deg / 0.3 m of the reference. Stage times are medians
over the clip's scans of one cloud's front end, interleaved across settings so that machine
drift hits all alike. Reference poses: careful ICP, good to about 0.1 m (not ground truth).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

DEFAULT_SETTINGS = ('', 'preprocess.voxel_size=0.3,features.fpfh_radius=1.5',
                    'preprocess.voxel_size=0.4,features.fpfh_radius=2.0')


def _chain(ref: dict, j: int, i: int) -> np.ndarray:
    T = np.eye(4)
    for k in range(i + 1, j + 1):
        T = T @ np.array(ref[f'{k}_to_{k - 1}'])
    return T


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--set', action='append', default=None, metavar='NAME=VALUE,...',
                   help="one setting per flag, overrides of the outdoor profile ('' = as is)")
    p.add_argument('--repeats', type=int, default=3, help='front-end timing rounds')
    args = p.parse_args(argv)
    from gpinet_ros.core.config import load_config, parse_override
    from gpinet_ros.evaluation.metrics import inlier_labels
    from gpinet_ros.core.geometry import pose_errors
    from gpinet_ros.core.io import read_points
    from gpinet_ros.core.pipeline import Registrator
    from gpinet_ros.core.resources import share_path

    data = share_path('data', 'kitti_clip')
    scans = [read_points(f) for f in sorted((data / 'velodyne').glob('*.bin'))]
    ref = json.loads((data / 'reference_poses.json').read_text())['pairs']
    settings = args.set if args.set is not None else list(DEFAULT_SETTINGS)
    regs = [Registrator(load_config('outdoor', dict(parse_override(o) for o in s.split(',')
                                                    if o))) for s in settings]
    times: list[dict[str, list[float]]] = [{} for _ in regs]
    feats: list[list] = [[] for _ in regs]
    for r in range(args.repeats):                       # interleaved: drift hits all alike
        for scan_i, scan in enumerate(scans):
            for k, reg in enumerate(regs):
                f = reg.features(scan)
                if r == 0:
                    feats[k].append(f)
                for stage, ms in f.timings_ms.items():
                    times[k].setdefault(stage, []).append(ms)
    print(f'KITTI clip, {len(scans)} scans; pairs 1-4 scans apart; inliers min-max per gap')
    head = f'{"setting":<52} {"points":>6} {"pre":>4} {"nrm":>4} {"fpfh":>4} |'
    print(head + ''.join(f' {"gap " + str(g):^15} |' for g in range(1, 5)))
    for k, (setting, reg) in enumerate(zip(settings, regs)):
        cfg = reg.config
        cells = []
        for gap in range(1, 5):
            inl, ok = [], 0
            for i in range(len(scans) - gap):
                T_ref = _chain(ref, i + gap, i)
                res = reg.register_features(feats[k][i + gap], feats[k][i])
                labels = inlier_labels(res.correspondences, T_ref, cfg.nsm.inlier_threshold)
                inl.append(int(labels.sum()))
                re, te = pose_errors(res.transform, T_ref)
                ok += res.success and re < 1.0 and te < 0.3
            cells.append(f' ok {ok}/{len(inl)} {min(inl):>3}-{max(inl):<3} |')
        med = {s: np.median(v) for s, v in times[k].items()}
        name = setting or (f'outdoor profile (voxel {cfg.preprocess.voxel_size}, '
                           f'fpfh r {cfg.features.fpfh_radius})')
        print(f'{name:<52} {len(feats[k][0].points):>6} {med["preprocess"]:4.0f} '
              f'{med["normals"]:4.0f} {med["fpfh"]:4.0f} |' + ''.join(cells))
    return 0


if __name__ == '__main__':
    sys.exit(main())
