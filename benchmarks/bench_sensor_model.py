"""Cost of measuring the sensor model (core/sensor.py) per cloud, beside a peer.

    python -m benchmarks.bench_sensor_model [--repeats 10]

For each bundled real cloud: points, median CPU ms of measure_sensor over --repeats calls, and
in the same run the median CPU ms of the pipeline's own first step on that cloud (the profile's
voxel grid, core/preprocess.voxel_downsample), so the two compare under the same load.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gpinet_ros.core.io import read_points
from gpinet_ros.core.preprocess import voxel_downsample
from gpinet_ros.core.resources import share_path
from gpinet_ros.core.sensor import measure_sensor

CLOUDS = ((('kitti_clip', 'velodyne', '000000.bin'), 0.5),
          (('mulran_kaist03', 'scans', '000000.pcd'), 0.5),
          (('livox_g3reg', 'source.pcd'), 0.5),
          (('3dmatch_redkitchen', 'cloud_bin_0.ply'), 0.05))


def _cpu_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(1e3 * (time.process_time() - t0))
    return float(np.median(times))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeats', type=int, default=10)
    args = ap.parse_args()
    print('| cloud | points | measure_sensor ms | voxel_downsample ms (voxel) |')
    print('|---|---|---|---|')
    for parts, voxel in CLOUDS:
        pts = read_points(share_path('data', *parts))
        m_ms = _cpu_ms(lambda: measure_sensor(pts), args.repeats)
        v_ms = _cpu_ms(lambda: voxel_downsample(pts, voxel), args.repeats)
        print(f'| {"/".join(parts)} | {len(pts)} | {m_ms:.1f} | {v_ms:.1f} ({voxel} m) |',
              flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
