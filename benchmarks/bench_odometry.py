"""Odometry per sensor class beside KISS-ICP, the same scans in one run, alternating.

    python -m benchmarks.bench_odometry [--sequences kitti,mulran,street16,street_solid,
                                         corridor_solid,room_solid,room_depth] [--set N=V]
                                        [--config auto|indoor|outdoor|presets|FILE.yaml]
                                        [--sweep NAME=V1,V2,...] [--stages] [--node]

Per sequence, scan by scan in lockstep in this process: core.odometry.OdometryEstimator
(update() + prepare_next(), the whole per-scan cost) and then KISS-ICP 1.3 with its defaults
(deskew off: no sequence has per-point times) on the same scan, so that both see the same
machine load. gpinet_ros runs what a user gets: config/odometry_auto.yaml (profile `auto`)
on every sequence, resolved on the first scan by core.auto.resolve_auto as gpinet-odometry
and the node do (the scale it measured is printed under the table). --config runs a named
preset or a YAML file instead, on every sequence; --config presets runs the hand-picked
presets of earlier tables (config/odometry.yaml for the LiDAR sequences and street_solid, the
indoor profile for corridor_solid, room_solid and room_depth). Sequences:
- KITTI clip (6 scans, HDL-64, 10 Hz): reference poses from careful ICP (~0.1 m, not ground
  truth).
- MulRan KAIST03, 21 keyframes ~1.2 m apart (OS1-64): SC-A-LOAM's SLAM poses as reference;
  no stamps (keyframes are not evenly timed).
- synthetic, ground truth (gpinet_ros/learning/synthetic/sequences.py, seed 0): street16
  (16-beam LiDAR, 9 m/s, 10 Hz) and street_solid (solid-state rosette LiDAR, 70 deg field of
  view, ~5k points, carried at 1.4 m/s, 2 Hz); corridor_solid and room_solid (the same LiDAR
  walked at 1.2 m/s, 2 Hz) and room_depth (depth camera, 0.7 m/s, 10 Hz).
Columns: end drift = error of the last published pose in the first scan's frame, % of the
reference path (and its rotation); worst step = largest error of a published step (between
consecutive published scans) against the reference; failed = scans with nothing published
(or an input error); paths = what served the scans; median / p90 ms per scan after the first;
ratio = gpinet_ros median / KISS-ICP median on that sequence.
Floors (issue 26): no failed scan, end drift no worse than KISS-ICP's, median <= 1.5x its.
--sweep runs the table once per value of one field (e.g. odometry.local_map_scans=0,5,10,20).
--node: issue 11's run of register_node over DDS on the KITTI clip with the perturbed-stream
scenarios (node median <= 50 ms and <= 2x KISS-ICP, every pair within 0.5 deg / 0.15 m).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
from dataclasses import dataclass
import time

import numpy as np

os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')     # as the node sets it (ros/node.py)
MAX_RE, MAX_TE = 0.5, 0.15


def _kiss_icp(scans: list[np.ndarray]) -> tuple[list[np.ndarray], list[float]]:
    from kiss_icp.config import load_config
    from kiss_icp.kiss_icp import KissICP

    cfg = load_config(None)
    cfg.data.deskew = False
    odo = KissICP(cfg)
    poses, times = [], []
    for s in scans:
        t0 = time.perf_counter()
        odo.register_frame(s, np.zeros(len(s)))
        times.append(time.perf_counter() - t0)
        poses.append(np.array(odo.last_pose))
    return poses, times[1:]


def _small_gicp(scans: list[np.ndarray], kind: str) -> tuple[list[np.ndarray], list[float]]:
    import small_gicp

    poses, times, motion = [np.eye(4)], [], np.eye(4)
    for prev, cur in zip(scans[:-1], scans[1:]):
        t0 = time.perf_counter()
        res = small_gicp.align(prev, cur, init_T_target_source=motion, registration_type=kind,
                               downsampling_resolution=0.3, max_correspondence_distance=1.0,
                               num_threads=2)
        times.append(time.perf_counter() - t0)
        motion = np.asarray(res.T_target_source)      # constant-velocity prior, as peers do
        poses.append(poses[-1] @ motion)
    return poses, times


def _library(config, scans: list[np.ndarray], stamps: list[float] | None = None):
    """core.odometry on the scans: (poses or None where nothing was accepted, times, paths)."""
    from gpinet_ros.core.odometry import OdometryEstimator
    from gpinet_ros.core.pipeline import Registrator

    odo = OdometryEstimator(Registrator(config))
    poses, times, paths = [], [], []
    for i, s in enumerate(scans):
        t0 = time.perf_counter()
        step = odo.update(s, None if stamps is None else stamps[i])
        odo.prepare_next()          # the whole per-scan cost (the node does it after publishing)
        times.append(time.perf_counter() - t0)
        poses.append(step.pose if step.accepted else None)
        paths.append(step.path)
    return poses, times[1:], paths


def _pair_errors(poses: list, refs: list[np.ndarray]) -> list[tuple[float, float] | None]:
    """Error of each pair j -> j-1 (None when either pose is missing) against refs[j-1]."""
    from gpinet_ros.core.geometry import invert, pose_errors

    out = []
    for j in range(1, len(poses)):
        if poses[j] is None or poses[j - 1] is None:
            out.append(None)
        else:
            out.append(pose_errors(invert(poses[j - 1]) @ poses[j], refs[j - 1]))
    return out


def _worst(errs: list) -> tuple[float, float] | None:
    got = [e for e in errs if e is not None]
    return (max(e[0] for e in got), max(e[1] for e in got)) if got else None


def _drift(poses: list, refs: list[np.ndarray]) -> str:
    """End drift of the last pose in the first one's frame: % of path, deg."""
    from gpinet_ros.core.geometry import invert, pose_errors

    if poses[0] is None or poses[-1] is None:
        return 'last scan not registered'
    T_ref = np.eye(4)
    for T in refs:
        T_ref = T_ref @ T
    path = sum(np.linalg.norm(T[:3, 3]) for T in refs)
    re, te = pose_errors(invert(poses[0]) @ poses[-1], T_ref)
    return f'{100 * te / path:5.2f} % ({te:.3f} m over {path:.1f} m), {re:.2f} deg'


def _row(name: str, times: list[float], errs: tuple[float, float] | None, extra: str = '') -> str:
    ms = 1e3 * np.asarray(times)
    err = f'{errs[0]:8.3f} {errs[1]:8.3f}' if errs else f'{"-":>8} {"-":>8}'
    return (f'{name:<44} {len(ms):>3} {np.median(ms):8.0f} {np.percentile(ms, 90):8.0f} '
            f'{ms.max():8.0f} {1e3 / np.median(ms):6.1f} | {err} {extra}')


HEADER = (f'{"method":<44} {"n":>3} {"med ms":>8} {"p90 ms":>8} {"max ms":>8} {"Hz":>6} | '
          f'{"RE deg":>8} {"TE m":>8}')


def _counts(paths: list[str]) -> str:
    names = [p for p in ('track', 'global', 'recovered', 'failed') if p in paths]
    return ', '.join(f'{paths.count(p)} {p}' for p in names)


def _stage_row(who: str, stages: dict) -> str:
    """One line of median ms per stage over tracked scans: {stage: [ms, ...]}."""
    return f'{who}, tracked scans, median ms per stage: ' + ', '.join(
        f'{k} {np.median(v):.1f}' for k, v in stages.items())


def _clip(args, config, overrides, scans, refs) -> tuple[list[str], float, float, bool, int]:
    """The node over DDS with KISS-ICP timed on each scan right after the node's answer (same
    load), then the library in lockstep with KISS-ICP and small_gicp, scan by scan."""
    from kiss_icp.config import load_config as kiss_config
    from kiss_icp.kiss_icp import KissICP

    from gpinet_ros.core.odometry import OdometryEstimator
    from gpinet_ros.core.pipeline import Registrator
    from gpinet_ros.core.resources import share_path
    from gpinet_ros.demo import run_node
    from gpinet_ros.ros.conversions import xyz_to_cloud

    kcfg = kiss_config(None)
    kcfg.data.deskew = False
    kiss: dict = {}

    def kiss_step(r: int, i: int) -> None:
        if i == 0:
            kiss['odo'] = KissICP(kcfg)
        t0 = time.perf_counter()
        kiss['odo'].register_frame(scans[i], np.zeros(len(scans[i])))
        if i:
            kiss.setdefault('times', []).append(time.perf_counter() - t0)
            kiss.setdefault('by_scan', {})[r, i] = kiss['times'][-1]

    node_args = argparse.Namespace(module=args.module, timeout=120.0, period=0.1, log=args.log)
    in_node: dict = {}
    paths: dict = {}
    node_stages: dict = {}
    runs, lats, code = run_node(node_args, [xyz_to_cloud(s, 'velodyne') for s in scans],
                                share_path('config', 'odometry.yaml'), repeats=args.repeats,
                                overrides=overrides, in_node=in_node, paths=paths,
                                after_scan=kiss_step, stages=node_stages)
    node_times = [v for lat in lats for k, v in lat.items() if k > 0]
    node_errs = []
    for r in runs:
        node_errs += _pair_errors([r.get(i) for i in range(len(scans))], refs)
    node_ok = bool(node_errs) and all(e is not None and e[0] <= MAX_RE and e[1] <= MAX_TE
                                      for e in node_errs)
    served = [p for (r, i), p in sorted(paths.items()) if i > 0]
    method = overrides.get('estimator.method', 'nsm')
    dds = ', large-message SHM' if args.fastdds_profile else ''
    rows = [_row(f'register_node ({method}{dds}), e2e over DDS', node_times or [float('nan')],
                 _worst(node_errs), _counts(served)),
            _row('KISS-ICP 1.3, timed between the node\'s scans', kiss['times'], None)]
    # lockstep: each scan through the library, then through each peer
    import small_gicp

    names = ('core.odometry library, same config', 'KISS-ICP 1.3 (frame-to-map)',
             'small_gicp GICP frame-to-frame', 'small_gicp point-to-plane frame-to-frame')
    times: dict = {n: [] for n in names}
    errs: dict = {n: [] for n in names}
    lib_paths = []
    for _ in range(args.repeats):
        odo, kodo = OdometryEstimator(Registrator(config)), KissICP(kcfg)
        poses = {n: [] for n in names}
        motion = {'GICP': np.eye(4), 'PLANE_ICP': np.eye(4)}
        for i, s in enumerate(scans):
            t0 = time.perf_counter()
            step = odo.update(s, 0.1 * i)
            odo.prepare_next()
            t1 = time.perf_counter()
            kodo.register_frame(s, np.zeros(len(s)))
            t2 = time.perf_counter()
            poses[names[0]].append(step.pose if step.accepted else None)
            poses[names[1]].append(np.array(kodo.last_pose))
            lap = [t1 - t0, t2 - t1]
            for name, kind in zip(names[2:], ('GICP', 'PLANE_ICP')):
                if i:
                    t3 = time.perf_counter()
                    res = small_gicp.align(scans[i - 1], s, init_T_target_source=motion[kind],
                                           registration_type=kind, downsampling_resolution=0.3,
                                           max_correspondence_distance=1.0, num_threads=2)
                    lap.append(time.perf_counter() - t3)
                    motion[kind] = np.asarray(res.T_target_source)   # constant velocity
                    poses[name].append(poses[name][-1] @ motion[kind])
                else:
                    poses[name].append(np.eye(4))
            if i:
                lib_paths.append(step.path)
                for name, t in zip(names, lap):
                    times[name].append(t)
        for name in names:
            errs[name] += _pair_errors(poses[name], refs)
    for name in names:
        extra = _counts(lib_paths) if name == names[0] else ''
        rows.append(_row(name, times[name], _worst(errs[name]), extra))
    med = 1e3 * float(np.median(node_times)) if node_times else float('inf')
    kiss_med = 1e3 * float(np.median(kiss['times']))
    transport = [lats[r][i] - in_node[r, i] for r, i in in_node if i > 0 and i in lats[r]]
    if transport:
        rows.append(f'register_node: of the end-to-end time, median '
                    f'{1e3 * np.median(transport):.0f} ms is outside the node (DDS transport of '
                    'the 2 MB scan and of the odometry message)')
    # the same scan, node then KISS-ICP right after: a ratio that the machine's slow and fast
    # phases (seconds long on these shared VMs) move far less than either time alone
    ratios = [lats[r][i] / kiss['by_scan'][r, i] for r in range(len(lats)) for i in lats[r]
              if i > 0 and (r, i) in kiss.get('by_scan', {}) and paths.get((r, i)) == 'track']
    if ratios:
        rows.append(f'register_node / KISS-ICP on the same tracked scan (KISS-ICP run right '
                    f'after the node\'s answer): median {np.median(ratios):.2f}, p10-p90 '
                    f'{np.percentile(ratios, 10):.2f}-{np.percentile(ratios, 90):.2f} '
                    f'({len(ratios)} scans)')
    stages: dict = {}
    for _ in range(args.repeats):
        odo = OdometryEstimator(Registrator(config))
        for i, s in enumerate(scans):
            step = odo.update(s, 0.1 * i)
            prepare_ms = odo.prepare_next()
            if step.path == 'track':
                for k, v in dict(step.timings_ms, prepare_next=prepare_ms).items():
                    stages.setdefault(k, []).append(v)
    rows.append(_stage_row('library', stages))
    in_stages: dict = {}                # the same stages inside the node (its /diagnostics)
    for key, values in node_stages.items():
        if paths.get(key) == 'track':
            for k, v in values.items():
                in_stages.setdefault(k, []).append(v)
    if in_stages:
        rows.append(_stage_row('register_node', in_stages))
    return rows, med, kiss_med, node_ok, code


def _rot_z(deg: float) -> np.ndarray:
    from gpinet_ros.core.geometry import axis_angle_matrix, make_transform

    return make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(deg)))


PERTURBED = [   # (name, [(scan, stamp s, yaw deg)]), as in test/ros/test_node_kidnap.py
    ('skipped 0->2->5', [(0, 0.0, 0), (2, 0.2, 0), (5, 0.5, 0)]),
    ('2 s pause', [(0, 0.0, 0), (1, 0.1, 0), (2, 0.2, 0), (3, 2.3, 0), (4, 2.4, 0)]),
    ('scan 2 rotated 90 deg', [(0, 0.0, 0), (1, 0.1, 0), (2, 0.2, 90), (3, 0.3, 0),
                               (4, 0.4, 0)]),
]


def _perturbed(config, scans, ref: dict) -> list[str]:
    from gpinet_ros.core.geometry import invert, pose_errors, transform_points

    rows = ['\nPerturbed clip streams (kidnap scenarios): per scan after the first, '
            f'RE deg / TE m against the perturbed reference; WRONG = beyond {MAX_RE} deg / '
            f'{MAX_TE} m']
    for name, plan in PERTURBED:
        clouds = [transform_points(_rot_z(yaw), scans[i]) for i, _, yaw in plan]
        truth = []
        for i, _, yaw in plan:
            T = np.eye(4)
            for j in range(plan[0][0] + 1, i + 1):
                T = T @ np.array(ref[f'{j}_to_{j - 1}'])
            truth.append(T @ invert(_rot_z(yaw)))
        lib, _, paths = _library(config, clouds, [s for _, s, _ in plan])
        kiss, _ = _kiss_icp(clouds)
        for label, poses in (('core.odometry', lib), ('KISS-ICP', kiss)):
            cells, wrong = [], 0
            for k in range(1, len(plan)):
                if poses[k] is None:
                    cells.append(f'scan {plan[k][0]}: not published ({paths[k]})')
                    continue
                re, te = pose_errors(invert(poses[0]) @ poses[k], truth[k])
                bad = re > MAX_RE or te > MAX_TE
                wrong += bad
                via = f' {paths[k]}' if label == 'core.odometry' else ''
                cells.append(f'scan {plan[k][0]}: {re:.2f}/{te:.2f}{via}'
                             f'{" WRONG" if bad else ""}')
            rows.append(f'  {name:<22} {label:<14} {wrong} wrong | ' + '; '.join(cells))
    return rows


def node_report(args) -> int:
    """Issue 11's floors: register_node on the KITTI clip over DDS, then perturbed streams."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.fastdds_profile:                # read when a participant is made: before rclpy.init
        for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
            os.environ[var] = str(Path(args.fastdds_profile).resolve())
    from gpinet_ros.core.config import load_config, parse_override
    from gpinet_ros.core.io import read_points
    from gpinet_ros.core.resources import share_path

    data = share_path('data', 'kitti_clip')
    scans = [read_points(f) for f in sorted((data / 'velodyne').glob('*.bin'))]
    ref = json.loads((data / 'reference_poses.json').read_text())['pairs']
    refs = [np.array(ref[f'{j}_to_{j - 1}']) for j in range(1, len(scans))]
    overrides = dict(parse_override(s) for s in args.set)
    config = load_config(share_path('config', 'odometry.yaml'), overrides)
    load = os.getloadavg()
    rows, med, kiss, node_ok, code = _clip(args, config, overrides, scans, refs)
    print(f'\nKITTI clip, {len(scans)} scans x {args.repeats} runs, {os.cpu_count()} CPUs '
          f'(shared; load average {load[0]:.1f} at the start); errors = worst pair against the '
          'reference poses; paths = what served each scan')
    print(HEADER)
    print('\n'.join(rows))
    print('\n'.join(_perturbed(config, scans, ref)))
    ratio = med / kiss
    print(f'\nfloors: node median {med:.0f} ms <= 50 ms: {"met" if med <= 50 else "NOT met"}; '
          f'<= 2x KISS-ICP ({kiss:.0f} ms in this run, ratio {ratio:.2f}): '
          f'{"met" if ratio <= 2 else "NOT met"}; every node pair within {MAX_RE} deg / '
          f'{MAX_TE} m: {"met" if node_ok else "NOT met"}; node exit code {code}')
    return 0 if code == 0 else 1


# --- per-sensor table -----------------------------------------------------------------------


@dataclass
class Track:
    """One sequence to run: scans, optional stamps, reference steps and the config source."""

    name: str
    sensor: str
    scans: list
    stamps: list | None
    refs: list                  # refs[j - 1] = T_{j-1, j}, reference
    config: str                 # a profile name or a YAML file
    truth: str                  # 'ground truth' or what the reference is


def _config_source(choice: str, preset: str) -> str:
    """The config a track runs: 'auto' = config/odometry_auto.yaml (the product's default),
    'presets' = the preset that fits the sequence (config/odometry.yaml for `outdoor`), else
    the named profile or YAML file."""
    from gpinet_ros.core.resources import share_path

    if choice == 'auto':
        return str(share_path('config', 'odometry_auto.yaml'))
    if choice == 'presets':
        return str(share_path('config', 'odometry.yaml')) if preset == 'outdoor' else preset
    return choice


def load_tracks(names: list[str], config: str = 'auto') -> list[Track]:
    from gpinet_ros.core.io import read_points
    from gpinet_ros.core.resources import share_path
    from gpinet_ros.learning.synthetic.sequences import make_sequence

    out = []
    for name in names:
        if name == 'kitti':
            data = share_path('data', 'kitti_clip')
            scans = [read_points(f) for f in sorted((data / 'velodyne').glob('*.bin'))]
            ref = json.loads((data / 'reference_poses.json').read_text())['pairs']
            refs = [np.array(ref[f'{j}_to_{j - 1}']) for j in range(1, len(scans))]
            out.append(Track('KITTI clip', 'HDL-64, 10 Hz', scans,
                             [0.1 * i for i in range(len(scans))], refs,
                             _config_source(config, 'outdoor'), 'ICP reference'))
        elif name == 'mulran':
            data = share_path('data', 'mulran_kaist03')
            scans = [read_points(f) for f in sorted((data / 'scans').glob('*.pcd'))]
            P = [np.vstack([np.array(line.split(), float).reshape(3, 4), [0, 0, 0, 1]])
                 for line in (data / 'slam_poses.txt').read_text().split('\n') if line.strip()]
            refs = [np.linalg.inv(P[j - 1]) @ P[j] for j in range(1, len(P))]
            out.append(Track('MulRan KAIST03 keyframes', 'OS1-64, ~1.2 m apart', scans, None,
                             refs, _config_source(config, 'outdoor'), 'SLAM reference'))
        else:
            seq = make_sequence(name)
            sensor = type(seq.sensor).__name__
            out.append(Track(f'synthetic {name}', f'{sensor}, {1 / seq.period:g} Hz',
                             seq.scans, seq.stamps, seq.relative(),
                             _config_source(config, seq.profile), 'ground truth'))
    return out


def _chain(refs: list, i: int, j: int) -> np.ndarray:
    T = np.eye(4)
    for k in range(i, j):
        T = T @ refs[k]
    return T


def _score(poses: list, refs: list) -> dict:
    """End drift and worst step of poses (None = not published) against the reference."""
    from gpinet_ros.core.geometry import invert, pose_errors

    got = [i for i, P in enumerate(poses) if P is not None]
    worst = (0.0, 0.0)
    for i, j in zip(got[:-1], got[1:]):
        e = pose_errors(invert(poses[i]) @ poses[j], _chain(refs, i, j))
        worst = (max(worst[0], e[0]), max(worst[1], e[1]))
    last = got[-1] if got else 0
    path = sum(np.linalg.norm(T[:3, 3]) for T in refs[:last])
    if last == 0 or got[0] != 0:
        return {'drift_pct': float('nan'), 'drift_deg': float('nan'), 'worst': worst,
                'last': last}
    re, te = pose_errors(invert(poses[0]) @ poses[last], _chain(refs, 0, last))
    return {'drift_pct': 100 * te / max(path, 1e-9), 'drift_deg': re, 'worst': worst,
            'last': last}


def run_track(track: Track, overrides: dict) -> dict:
    """gpinet_ros and KISS-ICP on each scan in turn: {'ours': ..., 'kiss': ..., 'scale': ...};
    profile auto is resolved on the first scan, as gpinet-odometry and the node do."""
    from kiss_icp.config import load_config as kiss_config
    from kiss_icp.kiss_icp import KissICP

    from gpinet_ros.core.auto import resolve_auto
    from gpinet_ros.core.config import config_from_flat, requested_flat
    from gpinet_ros.core.odometry import OdometryEstimator
    from gpinet_ros.core.pipeline import Registrator

    flat = requested_flat(track.config, overrides)
    config = config_from_flat(flat)
    explicit = set(flat) - {'profile'}      # these win over auto's, as in gpinet-odometry
    odo, scale = None, None
    kcfg = kiss_config(None)
    kcfg.data.deskew = False
    kiss = KissICP(kcfg)
    ours = {'poses': [], 'times': [], 'paths': [], 'second': [], 'messages': [], 'held': [],
            'stages': {}}
    theirs = {'poses': [], 'times': []}
    for i, scan in enumerate(track.scans):
        stamp = None if track.stamps is None else track.stamps[i]
        t0 = time.perf_counter()
        try:
            if odo is None:
                config, report = resolve_auto(config, scan, explicit=explicit)
                scale = report.text() if report else f'profile {config.profile}'
                odo = OdometryEstimator(Registrator(config))
            step = odo.update(scan, stamp)
            prepare_ms = odo.prepare_next()
            path, pose, second, message = step.path, step.pose if step.accepted else None, \
                step.second_opinion, step.message
            ours['held'].append(bool(step.accepted and step.held))
            if path == 'track':
                for k, v in dict(step.timings_ms, prepare_next=prepare_ms).items():
                    ours['stages'].setdefault(k, []).append(v)
        except ValueError as exc:           # an unusable scan (e.g. too few points): failed
            path, pose, second, message = 'error', None, '', str(exc)
            ours['held'].append(False)
        t1 = time.perf_counter()
        kiss.register_frame(scan, np.zeros(len(scan)))
        t2 = time.perf_counter()
        ours['poses'].append(pose)
        ours['paths'].append(path)
        ours['second'].append(second)
        ours['messages'].append(message)
        theirs['poses'].append(np.array(kiss.last_pose))
        if i:
            ours['times'].append(t1 - t0)
            theirs['times'].append(t2 - t1)
    return {'ours': dict(ours, **_score(ours['poses'], track.refs)),
            'kiss': dict(theirs, **_score(theirs['poses'], track.refs)), 'scale': scale}


TABLE_HEADER = (f'{"sequence":<26} {"method":<10} {"n":>4} {"failed":>6} {"drift %":>8} '
                f'{"drift deg":>9} {"worst deg":>9} {"worst m":>8} {"med ms":>7} '
                f'{"p90 ms":>7} {"ratio":>6}  paths')


def table_rows(track: Track, res: dict) -> list[str]:
    rows = []
    kiss_med = 1e3 * float(np.median(res['kiss']['times']))
    for method, key in (('gpinet_ros', 'ours'), ('KISS-ICP', 'kiss')):
        r = res[key]
        ms = 1e3 * np.asarray(r['times'])
        paths = r.get('paths', [])[1:]
        failed = sum(p in ('failed', 'error') for p in paths)
        counts = ''
        if paths:
            names = [p for p in ('track', 'global', 'recovered', 'failed', 'error') if p in paths]
            counts = ', '.join(f'{paths.count(p)} {p}' for p in names)
            seconds = [x for x in r['second'][1:] if x]
            if seconds:
                counts += ' (second opinion: ' + ', '.join(
                    f'{seconds.count(x)} {x}' for x in sorted(set(seconds))) + ')'
            if any(r['held']):
                counts += f' ({sum(r["held"])} with weak motions held by the prior)'
            if r['last'] != len(r['poses']) - 1:
                counts += f'; drift at scan {r["last"]}'
        ratio = f'{np.median(ms) / kiss_med:6.2f}' if key == 'ours' else f'{"":>6}'
        rows.append(f'{track.name:<26} {method:<10} {len(r["poses"]):>4} '
                    f'{failed if key == "ours" else "-":>6} {r["drift_pct"]:8.2f} '
                    f'{r["drift_deg"]:9.2f} {r["worst"][0]:9.2f} {r["worst"][1]:8.3f} '
                    f'{np.median(ms):7.1f} {np.percentile(ms, 90):7.1f} {ratio}  {counts}')
    return rows


def floors(track: Track, res: dict) -> str:
    o, k = res['ours'], res['kiss']
    failed = sum(p in ('failed', 'error') for p in o['paths'][1:])
    ratio = np.median(o['times']) / np.median(k['times'])
    checks = [('no failed scan', failed == 0),
              ('drift <= KISS-ICP', bool(o['drift_pct'] <= k['drift_pct'])),
              ('time <= 1.5x', bool(ratio <= 1.5))]
    return f'{track.name:<26} ' + ', '.join(
        f'{name}: {"met" if ok else "NOT met"}' for name, ok in checks)


def _failures(track: Track, res: dict) -> list[str]:
    """One line per scan that published nothing: its index and the estimator's message."""
    o = res['ours']
    return [f'  {track.name} scan {i}: {m}' for i, (p, m) in
            enumerate(zip(o['paths'], o['messages'])) if p in ('failed', 'error')]


def per_sensor(args) -> int:
    from gpinet_ros.core.config import parse_override

    overrides = dict(parse_override(s) for s in args.set)
    sweep = [(None, None)]
    if args.sweep:
        name, _, values = args.sweep.partition('=')
        sweep = [(name, parse_override(f'{name}={v}')[1]) for v in values.split(',')]
    tracks = load_tracks(args.sequences.split(','), args.config)
    load = os.getloadavg()
    print(f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, {os.cpu_count()} CPUs '
          f'(shared; load average {load[0]:.1f} at the start); config {args.config}; '
          f'overrides {overrides or "none"}')
    for name, value in sweep:
        over = dict(overrides, **({name: value} if name else {}))
        print(f'\n{name} = {value}' if name else '')
        print(TABLE_HEADER)
        notes, scales, details = [], [], []
        for track in tracks:
            res = run_track(track, over)
            print('\n'.join(table_rows(track, res)), flush=True)
            notes.append(floors(track, res))
            scales.append(f'{track.name:<26} {res["scale"]}')
            if args.stages and res['ours']['stages']:
                details.append(_stage_row(track.name, res['ours']['stages']))
            if args.failures:
                details += _failures(track, res)
        print('\nfloors (issue 26):\n' + '\n'.join(notes))
        print('\nconfig resolved on the first scan:\n' + '\n'.join(scales))
        if details:
            print('\n' + '\n'.join(details))
    print('\nreferences: ' + '; '.join(f'{t.name}: {t.truth}, {t.sensor}, config '
                                       f'{Path(t.config).name}' for t in tracks))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--sequences', default='kitti,mulran,street16,street_solid,corridor_solid,'
                                          'room_solid,room_depth')
    p.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                   help='config field for gpinet_ros, e.g. --set acceptance.free_space=false')
    p.add_argument('--config', default='auto', metavar='NAME|YAML',
                   help='auto (config/odometry_auto.yaml, the default a user gets) | indoor | '
                        'outdoor | a YAML file | presets (the preset that fits each sequence)')
    p.add_argument('--stages', action='store_true',
                   help='median ms per stage of the tracked scans, per sequence')
    p.add_argument('--failures', action='store_true',
                   help="each failed scan's message")
    p.add_argument('--sweep', default='', metavar='NAME=V1,V2',
                   help='one table per value, e.g. odometry.local_map_scans=0,5,10,20')
    p.add_argument('--node', action='store_true',
                   help="issue 11's register_node run over DDS on the KITTI clip instead")
    p.add_argument('--repeats', type=int, default=3, help='--node: plays of the clip')
    p.add_argument('--module', action='store_true', help='--node: python -m node')
    p.add_argument('--log', default='')
    p.add_argument('--fastdds-profile', default='', metavar='XML',
                   help='--node: Fast DDS profiles file for the node and the player')
    args = p.parse_args(argv)
    return node_report(args) if args.node else per_sensor(args)


if __name__ == '__main__':
    sys.exit(main())
