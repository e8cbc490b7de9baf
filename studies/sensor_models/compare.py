"""Real clouds against the synthetic sensor models, as core/sensor.py measures them.

    python studies/sensor_models/compare.py [--seeds 3]

Real: the bundled KITTI HDL-64 scan 0, MulRan OS1-64 keyframe 0, the Livox sample (every third
point of the G3Reg example source scan) and 3DMatch fragment cloud_bin_0. Synthetic: every
preset of gpinet_ros.learning.synthetic.sensors.PRESETS in its kind of scene (LiDARs in
streets, solid-state also walking in a building, cameras in furnished rooms), the median of
`--seeds` scenes. Prints a Markdown table (one row per cloud / preset).
"""

from __future__ import annotations

import argparse

import numpy as np

from gpinet_ros.core.io import read_points
from gpinet_ros.core.resources import share_path
from gpinet_ros.core.sensor import cloud_scale, measure_sensor
from gpinet_ros.learning.sensor_sets import CAM_TO_LIDAR
from gpinet_ros.learning.synthetic import indoor, outdoor
from gpinet_ros.learning.synthetic.sensors import PRESETS, DepthCamera, FusedFragment

REAL = (('KITTI HDL-64E', ('kitti_clip', 'velodyne', '000000.bin')),
        ('MulRan OS1-64 (downsampled)', ('mulran_kaist03', 'scans', '000000.pcd')),
        ('Livox (G3Reg sample, 1/3 of points)', ('livox_g3reg', 'source.pcd')),
        ('3DMatch fragment', ('3dmatch_redkitchen', 'cloud_bin_0.ply')))
NUMBERS = ('points', 'azimuth_step_deg', 'elevation_step_deg', 'az_width', 'el_width',
           'range_noise', 'spacing', 'spacing_growth', 'occlusion_share', 'median_range',
           'far_range', 'scale')


def _row(name: str, models: list) -> str:
    vals = {}
    for key in NUMBERS:
        got = []
        for m in models:
            if key == 'az_width':
                got.append(m.azimuth_fov_deg[1] - m.azimuth_fov_deg[0])
            elif key == 'el_width':
                got.append(m.elevation_fov_deg[1] - m.elevation_fov_deg[0])
            elif key == 'scale':
                got.append(cloud_scale(m))
            else:
                got.append(getattr(m, key))
        vals[key] = float(np.nanmedian(got)) if np.isfinite(got).any() else float('nan')
    vp = sum(m.has_viewpoint for m in models)
    return (f'| {name} | {vals["points"]:.0f} | {vp}/{len(models)} '
            f'| {vals["azimuth_step_deg"]:.2f} / {vals["elevation_step_deg"]:.2f} '
            f'| {vals["az_width"]:.0f} x {vals["el_width"]:.0f} | {vals["range_noise"]:.3f} '
            f'| {vals["spacing"]:.3f} | {vals["spacing_growth"]:.2f} '
            f'| {vals["occlusion_share"]:.3f} | {vals["median_range"]:.1f} / '
            f'{vals["far_range"]:.1f} | {vals["scale"]:.3f} |')


def _synthetic(sensor, where: str, seed: int):
    rng = np.random.default_rng(seed)
    if where == 'street':
        scene, street = outdoor.outdoor_scene(rng)
        found = outdoor.sample_lidar(scene, street, rng)
        pose = found[0] if found else None
    else:
        scene, room = (indoor.indoor_scene(rng) if where == 'room'
                       else indoor.warehouse_scene(rng))
        pose = indoor.sample_camera(scene, room, rng)
        if pose is not None and not isinstance(sensor, (DepthCamera, FusedFragment)):
            pose = pose @ CAM_TO_LIDAR
    if pose is None:
        return None
    noisy, _ = sensor.scan(scene, pose, rng)
    return measure_sensor(noisy) if len(noisy) >= 50 else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=3)
    args = ap.parse_args()
    print('| cloud | points | viewpoint | az / el step (deg) | FoV az x el (deg) '
          '| range noise (m) | spacing (m) | spacing growth | occlusion | median / far '
          'range (m) | scale (m) |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for name, parts in REAL:
        print(_row(f'real: {name}', [measure_sensor(read_points(share_path('data', *parts)))]),
              flush=True)
    places = {'kinect': ('room',), 'fused_fragment': ('room',),
              'avia': ('street', 'building'), 'avia_24k': ('street', 'building'),
              'horizon': ('street',)}
    for key, sensor in PRESETS.items():
        for where in places.get(key, ('street',)):
            models = [m for m in (_synthetic(sensor, where, 50 + s) for s in range(args.seeds))
                      if m is not None]
            if models:
                print(_row(f'synthetic {key} ({where})', models), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
