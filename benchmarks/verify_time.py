#!/usr/bin/env python3
"""verify() alone on two test pairs at their true pose: best of 7 calls, wall / process CPU ms.

    python benchmarks/verify_time.py

Fresh clouds each call (structure masks, range image and constraint scores computed inside,
as for a new pair): the cold half of bench_verification.verify_cpu. Small enough to run
from two checkouts in turn (`cd OTHER && PYTHONPATH=. python .../verify_time.py`), which is
how a code change is told from the machine's speed phases.
"""

from bench_verification import verify_cpu   # benchmarks/, on the path when run as a script
from gpinet_ros.core.config import profile_config
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning.verification_sets import labelled_pairs


def main() -> None:
    cells = []
    for profile, name in (('indoor', '3dmatch/4_to_0'), ('outdoor', 'kitti/1_to_0')):
        reg = Registrator(profile_config(profile))
        pair = next(iter(labelled_pairs(profile, 'test', {name})))
        wall, cpu, _, _ = verify_cpu(pair, reg, pair.T_target_source, repeats=7)
        cells.append(f'{profile} {name}: {wall:.1f} / {cpu:.1f} ms')
    print('; '.join(cells))


if __name__ == '__main__':
    main()
