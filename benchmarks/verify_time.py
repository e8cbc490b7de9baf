#!/usr/bin/env python3
"""verify() alone on two test pairs at their true pose: best of 7 calls, wall / process CPU ms.

    python -m benchmarks.verify_time [--profiles indoor,outdoor] [--set SECTION.FIELD=VALUE]

Fresh clouds each call (structure masks, range image and constraint scores computed inside,
as for a new pair): the cold half of bench_verification.verify_cpu. Small enough to run
from two checkouts in turn (`cd OTHER && python -m benchmarks.verify_time`), which is
how a code change is told from the machine's speed phases.
"""

import argparse

from benchmarks.bench_verification import verify_cpu
from gpinet_ros.core.cli_common import add_set_option, parse_sets
from gpinet_ros.core.config import profile_config, with_overrides
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning.verification_sets import labelled_pairs

PAIRS = {'indoor': '3dmatch/4_to_0', 'outdoor': 'kitti/1_to_0'}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--profiles', default='indoor,outdoor')
    add_set_option(p, 'acceptance.max_verify_points=3000')
    args = p.parse_args()
    cells = []
    for profile in args.profiles.split(','):
        name = PAIRS[profile]
        reg = Registrator(with_overrides(profile_config(profile), parse_sets(args.set)))
        pair = next(iter(labelled_pairs(profile, 'test', {name})))
        wall, cpu, _, _ = verify_cpu(pair, reg, pair.T_target_source, repeats=7)
        cells.append(f'{profile} {name}: {wall:.1f} / {cpu:.1f} ms')
    print('; '.join(cells))


if __name__ == '__main__':
    main()
