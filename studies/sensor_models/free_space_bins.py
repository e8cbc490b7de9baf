"""How the free-space share of correct poses depends on how the target's range image is made.

    python studies/sensor_models/free_space_bins.py [--classes spin16,solid_state,...]

For every positive of the test split of each class (learning/sensor_sets.py), at the true
pose, the share of the (downsampled, stride-sampled as in verification) source points that
lie in the target's free space (core/verification.free_space_violation, margin 2 x
acceptance.overlap_radius), with the target's range image built

- 'today': from the downsampled target, 1-degree bins (acceptance.free_space_bin_deg);
- 'raw 1deg': from the raw target, 1-degree bins;
- 'raw model': from the raw target, square bins of 2 x the larger measured angular step
  (core/sensor.py), and only source points where the target sensor looked (its coverage).

Bins are square and about the cloud's own axes (verification.range_image), so 'raw model' is
an approximation of a range image in the sensor's frame. Prints per class the median and
maximum over the positives (the preset's veto: outdoor 0.06, indoor 0.1).
"""

from __future__ import annotations

import argparse

import numpy as np

from gpinet_ros.core.config import profile_config
from gpinet_ros.core.geometry import transform_points
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.sensor import measure_sensor
from gpinet_ros.core.verification import free_space_violation, range_image
from gpinet_ros.learning.sensor_sets import CLASSES, sensor_pairs


def _shares(reg, pair) -> tuple[float, float, float]:
    acc = reg.config.acceptance
    src, tgt = reg.features(pair.src), reg.features(pair.tgt)
    rows = np.arange(0, len(src.points), max(1, -(-len(src.points) // acc.max_verify_points)))
    moved = transform_points(pair.T_target_source, src.points[rows])
    margin = 2.0 * acc.overlap_radius
    bin_today = acc.free_space_bin_deg
    today, _ = free_space_violation(moved, range_image(tgt.points, bin_today), bin_today, margin)
    raw, _ = free_space_violation(moved, range_image(pair.tgt, bin_today), bin_today, margin)
    model = measure_sensor(pair.tgt)
    step = 2.0 * max(model.azimuth_step_deg, model.elevation_step_deg)
    looked = moved[model.looked(moved)]
    fitted = (free_space_violation(looked, range_image(pair.tgt, step), step, margin)[0]
              if len(looked) else 0.0)
    return today, raw, fitted


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--classes', default=','.join(CLASSES))
    args = ap.parse_args()
    print('| class | positives | today median / max | raw 1deg median / max '
          '| raw model median / max |')
    print('|---|---|---|---|---|')
    for name in args.classes.split(','):
        reg = Registrator(profile_config(CLASSES[name].profile))
        got = []
        for pair in sensor_pairs(name, 'test'):
            if pair.T_target_source is None:
                continue
            try:
                got.append(_shares(reg, pair))
            except ValueError:              # too few points after the preset's voxels
                continue
        if not got:
            print(f'| {name} | 0 | - | - | - |')
            continue
        a = np.array(got)
        cells = ' | '.join(f'{np.median(a[:, k]):.3f} / {a[:, k].max():.3f}' for k in range(3))
        print(f'| {name} | {len(a)} | {cells} |', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
