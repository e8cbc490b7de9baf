#!/usr/bin/env python3
"""verify() alone on two test pairs at their true pose: best of 7 calls, wall / process CPU ms.

    python benchmarks/verify_time.py

Fresh clouds each call (the structure mask computed inside, as for a new pair). Small enough to
run from two checkouts in turn (`cd OTHER && PYTHONPATH=. python .../verify_time.py`), which
is how a code change is told from the machine's speed phases.
"""

import time

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.features import CloudFeatures
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.verification import verify
from gpinet_ros.learning.verification_sets import labelled_pairs


def main() -> None:
    cells = []
    for profile, name in (('indoor', '3dmatch/4_to_0'), ('outdoor', 'kitti/1_to_0')):
        reg = Registrator(profile_config(profile))
        pair = next(iter(labelled_pairs(profile, 'test', {name})))
        src, tgt = reg.features(pair.src), reg.features(pair.tgt)
        runs = []
        for _ in range(7):
            s, t = (CloudFeatures(f.points, f.normals, f.keypoints, f.fpfh, {}, f.icp)
                    for f in (src, tgt))
            for fresh, known in ((s, src), (t, tgt)):
                fresh.__dict__['constraint'] = known.constraint
            w0, c0 = time.perf_counter(), time.process_time()
            verify(s, t, pair.T_target_source, reg.config)
            runs.append((1e3 * (time.perf_counter() - w0), 1e3 * (time.process_time() - c0)))
        cells.append(f'{profile} {name}: {min(w for w, _ in runs):.1f} / '
                     f'{min(c for _, c in runs):.1f} ms')
    print('; '.join(cells))


if __name__ == '__main__':
    main()
