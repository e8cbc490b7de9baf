"""`gpinet-odometry DATA`: odometry over recorded scans, without ROS, with files to look at.

    gpinet-odometry data/kitti_clip --gt data/kitti_clip/poses_kitti.txt
    gpinet-odometry my_bag/ --topic /velodyne_points --map map.ply

DATA is a rosbag2 (sqlite3 or mcap), a KITTI sequence folder or a folder of scans
(offline/sources.py). Each scan goes through OdometryEstimator.update() in order. Written into
--out (default: a new folder gpinet_results/<time>_<name> under the current directory):
poses_tum.txt and poses_kitti.txt (one line per published scan, T_odom_scan), scans.csv (one
row per scan: stamp, path, confidence, inliers, position, milliseconds per stage), config.yaml
(the config used: `--profile config.yaml` repeats the run) and trajectory.png; with --map, the
published scans in the odometry frame as one voxelised cloud. With --gt, the summary table
adds ATE, RPE and end drift (offline/trajectory.py, computed by evo).

Exit codes: 0 done; 1 no scan could be registered; 2 bad input, arguments or config (one line
on stderr); 130 interrupted.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from dataclasses import dataclass
import datetime
from pathlib import Path
import sys

import numpy as np

from gpinet_ros.core.cli_common import add_set_option, parse_sets, run_command
from gpinet_ros.core.io import SUFFIXES
from gpinet_ros.core.profiles import AUTO, PIPELINE_DEFAULT, PROFILES

PROG = 'gpinet-odometry'
PROFILE = PIPELINE_DEFAULT      # auto: scales from the first scan, the nearest preset's rest
EXTRAS = ('evo', 'matplotlib', 'tqdm')
MAP_BATCH = 50                  # published scans between re-voxelisations of the map


@dataclass
class ScanRow:
    """What happened to one scan (a row of scans.csv)."""

    index: int
    name: str
    stamp: float
    path: str                   # origin, track, global, recovered, failed, unreadable, unusable
    accepted: bool = False
    confidence: float = 0.0
    inliers: int = 0
    pose: np.ndarray | None = None
    message: str = ''
    timings_ms: dict = dataclasses.field(default_factory=dict)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description='Odometry over recorded scans (rosbag2, '
                                'KITTI sequence or folder of scans) without ROS, with '
                                'trajectories, a per-scan table and plots to look at.',
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog='\n'.join(__doc__.split('\n')[2:]))
    p.add_argument('data', help='rosbag2 (folder or .db3 / .mcap), KITTI sequence folder '
                                '(velodyne/*.bin) or folder of .ply .pcd .bin .npy scans')
    p.add_argument('--topic', default='', help='PointCloud2 topic of a bag (needed when it '
                                               'has several)')
    p.add_argument('--rate', type=float, default=10.0,
                   help='scans per second, for stamps of folders (and KITTI without '
                        'times.txt): scan n at n / rate (default 10)')
    p.add_argument('--profile', default=PROFILE,
                   help=f'{AUTO} (scales measured on the first scan) | {" | ".join(PROFILES)} | '
                        f'a YAML/params file (default: {PROFILE}); fields given by a file or '
                        "--set win over auto's")
    add_set_option(p, 'odometry.local_map_scans=20')
    p.add_argument('--out', help='output folder (default: a new folder under '
                                 './gpinet_results/)')
    p.add_argument('--gt', help='reference poses, TUM (stamped) or KITTI (one line per scan '
                                'of DATA): adds ATE / RPE / end drift to the summary')
    p.add_argument('--map', metavar='PLY', help='write the published scans as one voxelised '
                                                'cloud (.ply .pcd .npy .bin)')
    p.add_argument('--map-voxel', type=float, default=0.0, metavar='M',
                   help='voxel of --map in metres (default: the profile\'s preprocess.voxel_size)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(PROG, lambda: _command(args))


def _check_extras() -> None:
    import importlib.util

    missing = [m for m in EXTRAS if importlib.util.find_spec(m) is None]
    if missing:
        raise ValueError(f'needs {", ".join(missing)}: pip install {" ".join(missing)} '
                         '(or the package\'s [offline] extra)')


def _out_folder(args: argparse.Namespace) -> Path:
    if args.out:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise ValueError(f'--out {out}: exists and is not a folder')
        out.mkdir(parents=True, exist_ok=True)
        return out
    stamp = datetime.datetime.now().strftime('%Y%m%d_%H%M%S')
    name = Path(args.data).resolve().name or 'data'
    base = Path.cwd() / 'gpinet_results' / f'{stamp}_{name}'
    out, n = base, 1
    while out.exists():
        out, n = base.with_name(f'{base.name}_{n}'), n + 1
    out.mkdir(parents=True)
    return out


def _command(args: argparse.Namespace) -> int:
    from gpinet_ros.core.config import config_from_flat, requested_flat
    from gpinet_ros.offline.sources import open_source
    from gpinet_ros.offline.trajectory import read_reference

    _check_extras()
    flat = requested_flat(args.profile, parse_sets(args.set))
    config = config_from_flat(flat)
    args.explicit = set(flat) - {'profile'}
    source = open_source(args.data, args.topic, args.rate)
    if args.gt:     # fail before the run: a bad file or a KITTI file of the wrong length
        read_reference(args.gt, np.arange(source.count, dtype=np.float64), source.calibration)
    if args.map_voxel < 0:
        raise ValueError(f'--map-voxel must be positive, got {args.map_voxel:g}')
    if args.map and Path(args.map).suffix.lower() not in SUFFIXES:
        raise ValueError(f'--map {args.map}: expected a {" / ".join(SUFFIXES)} file')
    out = _out_folder(args)
    print(f'{PROG}: {source.description}: {source.count} scans; profile {config.profile}; '
          f'results in {out}', flush=True)
    rows, map_cloud, config, scale = _odometry(source, config, args)
    return _write_results(out, rows, config, source, args, map_cloud, scale)


def _odometry(source, config, args: argparse.Namespace):
    """Every scan of the source through OdometryEstimator.update(), in order; profile auto
    is resolved on the first readable scan. (rows, map, config used, ScaleReport or None)."""
    from tqdm import tqdm

    from gpinet_ros.core.auto import resolve_auto
    from gpinet_ros.core.odometry import OdometryEstimator
    from gpinet_ros.core.pipeline import Registrator

    estimator, map_cloud, scale = None, None, None
    rows: list[ScanRow] = []
    bar = tqdm(source.scans(), total=source.count, desc=PROG, unit='scan',
               disable=args.no_progress, file=sys.stderr, dynamic_ncols=True)
    for scan in bar:
        if scan.points is None:
            rows.append(ScanRow(scan.index, scan.name, scan.stamp, 'unreadable',
                                message=scan.error))
            bar.write(f'{PROG}: warning: scan {scan.name} unreadable, skipped: {scan.error}',
                      file=sys.stderr)
            continue
        if estimator is None:           # the first readable scan: resolve auto, then start
            config, scale = resolve_auto(config, scan.points, explicit=args.explicit)
            if scale is not None:
                bar.write(f'{PROG}: scale: {scale.text()}', file=sys.stderr)
            estimator = OdometryEstimator(Registrator(config))
            if estimator.registrator.fallback_reason:
                bar.write(f'{PROG}: warning: {estimator.registrator.fallback_reason}',
                          file=sys.stderr)
            map_cloud = _Map(config, args.map_voxel) if args.map else None
        try:
            step = estimator.update(scan.points, scan.stamp, scan.times)
        except ValueError as exc:       # an unusable cloud or a stamp out of order
            rows.append(ScanRow(scan.index, scan.name, scan.stamp, 'unusable', message=str(exc)))
            bar.write(f'{PROG}: warning: scan {scan.name} skipped: {exc}', file=sys.stderr)
            continue
        rows.append(ScanRow(scan.index, scan.name, scan.stamp, step.path, step.accepted,
                            float(step.confidence), int(step.num_inliers), step.pose.copy(),
                            step.message, dict(step.timings_ms)))
        if step.accepted and map_cloud is not None:
            map_cloud.add(scan.points, step.pose)
        bar.set_postfix_str(step.path)
    bar.close()
    return rows, map_cloud, config, scale


class _Map:
    """Published scans in the odometry frame, voxelised (per scan, and again every MAP_BATCH
    scans and at the end, so that memory stays bounded by the mapped volume)."""

    def __init__(self, config, voxel: float) -> None:
        self.pre = config.preprocess
        self.voxel = voxel or self.pre.voxel_size
        self.parts: list[np.ndarray] = []

    def add(self, points: np.ndarray, pose: np.ndarray) -> None:
        from gpinet_ros.core.geometry import transform_points
        from gpinet_ros.core.preprocess import valid_points, voxel_downsample

        xyz = voxel_downsample(valid_points(points, self.pre.min_range, self.pre.max_range),
                               self.voxel)
        self.parts.append(transform_points(pose, xyz))
        if len(self.parts) >= MAP_BATCH:
            self.parts = [self.cloud()]

    def cloud(self) -> np.ndarray:
        from gpinet_ros.core.preprocess import voxel_downsample

        if not self.parts:
            return np.zeros((0, 3))
        return voxel_downsample(np.concatenate(self.parts), self.voxel)


def _write_scans_csv(path: Path, rows: list[ScanRow]) -> None:
    stages = list(dict.fromkeys(k for r in rows for k in r.timings_ms))
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['index', 'name', 'stamp', 'path', 'published', 'confidence', 'inliers',
                    'x', 'y', 'z'] + [f'{s}_ms' for s in stages] + ['message'])
        for r in rows:
            xyz = [f'{v:.4f}' for v in r.pose[:3, 3]] if r.pose is not None else ['', '', '']
            w.writerow([r.index, r.name, f'{r.stamp:.9f}', r.path, int(r.accepted),
                        f'{r.confidence:.4f}', r.inliers, *xyz]
                       + [f'{r.timings_ms[s]:.2f}' if s in r.timings_ms else '' for s in stages]
                       + [r.message])


def _write_results(out: Path, rows: list[ScanRow], config, source, args: argparse.Namespace,
                   map_cloud, scale=None) -> int:
    import yaml

    from gpinet_ros.core.io import write_points
    from gpinet_ros.offline.plots import trajectory_figure
    from gpinet_ros.offline.trajectory import (read_reference, reference_positions, trajectory,
                                               trajectory_errors, write_trajectory)

    published = [r for r in rows if r.accepted]
    _write_scans_csv(out / 'scans.csv', rows)
    # the resolved config (profile auto: the preset and the measured scales), so that
    # `--profile config.yaml` repeats the run; the scale report as a comment above it
    head = ''.join(f'# {line}\n' for line in yaml.safe_dump(
        {'scale': scale.summary()}, sort_keys=False).splitlines()) if scale else ''
    (out / 'config.yaml').write_text(head + yaml.safe_dump(dataclasses.asdict(config),
                                                           sort_keys=False))
    if not published:
        print(f'{PROG}: no scan could be registered; see {out / "scans.csv"}', file=sys.stderr)
        return 1
    est = trajectory([r.stamp for r in published], [r.pose for r in published])
    write_trajectory(out, est)
    metrics, ref_xyz = None, None
    if args.gt:
        ref = read_reference(args.gt, np.array([r.stamp for r in rows]), source.calibration)
        metrics = trajectory_errors(est, ref)
        ref_xyz = reference_positions(ref, est)
    posed = [r for r in rows if r.pose is not None]
    name = Path(args.data).name or str(args.data)
    trajectory_figure(out / 'trajectory.png', np.array([r.pose[:3, 3] for r in posed]),
                      [r.path for r in posed], ref_xyz,
                      f'{PROG} {name}: {len(published)} of {len(rows)} scans published')
    if map_cloud is not None:
        cloud = map_cloud.cloud()
        write_points(args.map, cloud)
        print(f'{PROG}: map {args.map}: {len(cloud)} points ({map_cloud.voxel:g} m voxels)')
    print(summary_table(rows, metrics))
    if scale is not None:
        print(f'scale: {scale.text()}')
    print(f'{PROG}: wrote {", ".join(sorted(p.name for p in out.iterdir()))} in {out}')
    return 0


def summary_table(rows: list[ScanRow], metrics: dict | None) -> str:
    """The printed summary: scans per path, timing and, with a reference, the errors."""
    count = {p: sum(r.path == p for r in rows) for p in
             ('origin', 'track', 'global', 'recovered', 'failed', 'unreadable', 'unusable')}
    published = sum(r.accepted for r in rows)
    totals = [r.timings_ms['total'] for r in rows if 'total' in r.timings_ms]
    lines = [('Scans', f'{len(rows)}', ''),
             ('Published (origin + track + global + recovered)', f'{published}', ''),
             *[(f'  {p}', f'{n}', '') for p, n in count.items()
               if n or p in ('track', 'failed')]]
    if metrics:
        m = metrics
        lines += [
            ('ATE translation (RMSE, SE(3)-aligned)', f'{m["ate_m"]:.3f}', 'm'),
            ('ATE rotation (RMSE, first poses aligned)', f'{m["ate_deg"]:.3f}', 'deg'),
            ('RPE translation (RMSE, per scan)', f'{m["rpe_m"]:.3f}', 'm'),
            ('RPE rotation (RMSE, per scan)', f'{m["rpe_deg"]:.3f}', 'deg'),
            ('End drift (last pose error / path length)', f'{m["end_drift_pct"]:.2f}', '%'),
            ('Reference path length', f'{m["path_length_m"]:.2f}', 'm'),
            ('Poses associated with the reference', f'{m["associated"]}', ''),
        ]
    if totals:      # the median: the first scan also pays one-time library start-up
        lines += [('Time per scan (median; max)', f'{np.median(totals):.0f}; '
                   f'{np.max(totals):.0f}', 'ms'),
                  ('Frequency (1 / median time per scan)', f'{1e3 / np.median(totals):.1f}',
                   'Hz')]
    w0 = max(len(a) for a, _, _ in lines + [('Metric', '', '')])
    w1 = max(len(b) for _, b, _ in lines + [('', 'Value', '')])
    w2 = max(len(c) for _, _, c in lines + [('', '', 'Units')])
    rule = f'+-{"-" * w0}-+-{"-" * w1}-+-{"-" * w2}-+'
    out = [rule, f'| {"Metric":<{w0}} | {"Value":>{w1}} | {"Units":<{w2}} |', rule]
    out += [f'| {a:<{w0}} | {b:>{w1}} | {c:<{w2}} |' for a, b, c in lines]
    return '\n'.join(out + [rule])


if __name__ == '__main__':
    sys.exit(main())
