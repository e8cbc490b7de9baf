"""gpinet-demo (`make demo`): LiDAR odometry over DDS on the bundled KITTI clip.

Starts register_node in odometry mode as its own process, plays data/kitti_clip into it on
`points`, collects `odometry`, and prints per-pair and final rotation / translation error
against the clip's reference poses (careful ICP, good to about 0.1 m; not ground truth) and the
end-to-end latency, beside point-to-plane ICP (small_gicp, from identity) on the same scans.
Exit code 0 iff every pair is within --max-rot-deg and --max-trans-m of the reference.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='gpinet-demo', description=__doc__.split('\n')[0])
    p.add_argument('--data', default='', help='clip folder (default: the bundled kitti_clip)')
    p.add_argument('--params', default='', help='params file (default: config/odometry.yaml)')
    p.add_argument('--max-rot-deg', type=float, default=0.5)
    p.add_argument('--max-trans-m', type=float, default=0.15)
    p.add_argument('--timeout', type=float, default=90.0,
                   help='seconds to wait for the node to start and for each result')
    p.add_argument('--period', type=float, default=0.1, help='scan period of the stamps (s)')
    p.add_argument('--module', action='store_true',
                   help='run `python -m gpinet_ros.ros.node` even when a colcon install exists')
    p.add_argument('--log', default='', help='write the node output here (default: inherit)')
    return p


def _icp_baseline(scans: list[np.ndarray]) -> list[tuple[np.ndarray, float]]:
    """Point-to-plane ICP (small_gicp) from identity, scan j -> scan j-1: (T, seconds)."""
    import small_gicp

    out = []
    for prev, cur in zip(scans[:-1], scans[1:]):
        t0 = time.perf_counter()
        res = small_gicp.align(prev, cur, registration_type='PLANE_ICP',
                               downsampling_resolution=0.3, max_correspondence_distance=1.0,
                               num_threads=2, max_iterations=50)
        out.append((np.asarray(res.T_target_source), time.perf_counter() - t0))
    return out


def run_node(args: argparse.Namespace, clouds: list, params: Path, repeats: int = 1,
             overrides: dict | None = None, in_node: dict | None = None,
             paths: dict | None = None, after_scan: Any = None,
             stages: dict | None = None) -> tuple[list[dict], list[dict], int]:
    """Play the clouds through the node ``repeats`` times (reset service in between);
    ``overrides`` are extra ``-p name:=value`` parameters.

    Returns per repeat [{scan: pose}], [{scan: latency s}] and the node's exit code.
    ``in_node``, when given, receives {(repeat, scan): s} of the node's own latency (callback
    to publish, from /diagnostics), so that the transport's share can be told apart;
    ``paths``, when given, {(repeat, scan): odometry path} (track / global / recovered ...);
    ``stages``, when given, {(repeat, scan): {stage: ms}}, the node's time_*_ms values;
    ``after_scan(repeat, scan)``, when given, runs after each scan's answer, while the node is
    idle (a benchmark times a peer on the same scan, under the same machine load).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from nav_msgs.msg import Odometry
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import Trigger

    from gpinet_ros.ros.conversions import ns_to_stamp, stamp_to_ns, transform_to_matrix
    from gpinet_ros.ros.process import installed_executable, node_command, start_node, stop_node

    from gpinet_ros.ros.transport import apply_transport_profile

    exe = None if args.module else installed_executable()
    # reliable: a best-effort reader can miss the first scan while discovery settles, and
    # the demo sends each scan once (test_node_conventions.py plays the shipped defaults)
    cmd = node_command(params, {'qos.reliable': True, **(overrides or {})}, executable=exe)
    print(f'node: {" ".join(cmd)}')
    print(apply_transport_profile())            # for this process and the node it starts
    proc = start_node(cmd, log_path=args.log or None)
    rclpy.init()
    probe = rclpy.create_node('gpinet_demo_probe')
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    poses, failures, node_latency, node_path, sent = {}, {}, {}, {}, []
    node_stages: dict = {}
    pub = probe.create_publisher(PointCloud2, 'points', reliable)
    probe.create_subscription(Odometry, 'odometry', lambda m: poses.setdefault(
        stamp_to_ns(m.header.stamp), (time.monotonic(), transform_to_matrix(m.pose.pose))),
        reliable)

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            values = {v.key: v.value for v in s.values}
            if 'latency_ms' in values and 'stamp_ns' in values:
                node_latency[int(values['stamp_ns'])] = float(values['latency_ms']) / 1e3
            if 'odometry_path' in values and 'stamp_ns' in values:
                node_path[int(values['stamp_ns'])] = values['odometry_path']
                node_stages[int(values['stamp_ns'])] = {
                    k[5:-3] if k.startswith('time_') else k[:-3]: float(v)
                    for k, v in values.items()
                    if k.startswith('time_') and k.endswith('_ms') or k == 'latency_ms'}
            if (s.name.startswith('gpinet_register') and s.level != DiagnosticStatus.OK
                    and any(w in s.message for w in ('nothing published', 'skipped', 'error'))):
                failures[time.monotonic()] = s.message

    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    results, all_latencies = [], []
    try:
        deadline = time.monotonic() + args.timeout
        while pub.get_subscription_count() < 1 or probe.count_publishers('odometry') < 1:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError('register_node did not come up (exit code '
                                   f'{proc.poll()}); rerun with --log node.log')
            rclpy.spin_once(probe, timeout_sec=0.1)
        reset = probe.create_client(Trigger, 'gpinet_register/reset')     # the node's ~/reset
        for r in range(repeats):
            if r:
                future = reset.call_async(Trigger.Request())
                rclpy.spin_until_future_complete(probe, future, timeout_sec=args.timeout)
            result, latencies = {}, {}
            base = time.time_ns()
            for i, cloud in enumerate(clouds):
                stamp = base + int(i * args.period * 1e9)
                cloud.header.stamp = ns_to_stamp(stamp)
                sent.append((r, i, stamp))
                t_sent = time.monotonic()
                pub.publish(cloud)
                deadline = t_sent + args.timeout
                while stamp not in poses and time.monotonic() < deadline:
                    if any(t > t_sent for t in failures):
                        break
                    # returns as soon as the answer (or a failure report) arrives; a short
                    # timeout would only poll, and each rclpy spin_once costs ~0.5 ms of CPU
                    # taken from the node being timed (2 cores, the node runs 2 threads)
                    rclpy.spin_once(probe, timeout_sec=0.1)
                if stamp in poses:
                    result[i] = poses[stamp][1]
                    latencies[i] = poses[stamp][0] - t_sent
                    end = time.monotonic() + 1.0    # its /diagnostics: the node is done with it
                    while stamp not in node_latency and time.monotonic() < end:
                        rclpy.spin_once(probe, timeout_sec=0.1)
                else:
                    why = [m for t, m in failures.items() if t > t_sent] or ['no odometry in time']
                    print(f'scan {i}: no odometry ({why[-1]})')
                if after_scan is not None:
                    after_scan(r, i)
            results.append(result)
            all_latencies.append(latencies)
        end = time.monotonic() + 1.0                    # the last scan's /diagnostics
        while sent and sent[-1][2] not in node_latency and time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.01)
        if in_node is not None:
            in_node.update({(r, i): node_latency[st] for r, i, st in sent if st in node_latency})
        if paths is not None:
            paths.update({(r, i): node_path[st] for r, i, st in sent if st in node_path})
        if stages is not None:
            stages.update({(r, i): node_stages[st] for r, i, st in sent if st in node_stages})
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        code = stop_node(proc)
    return results, all_latencies, code


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from gpinet_ros.core.cli_common import fail
    from gpinet_ros.core.geometry import invert, pose_errors
    from gpinet_ros.core.io import read_points
    from gpinet_ros.core.resources import share_path

    try:
        data = Path(args.data) if args.data else share_path('data', 'kitti_clip')
        params = Path(args.params) if args.params else share_path('config', 'odometry.yaml')
        files = sorted((data / 'velodyne').glob('*.bin'))
        ref = json.loads((data / 'reference_poses.json').read_text())['pairs']
    except (ValueError, OSError) as exc:
        return fail('gpinet-demo', str(exc))
    from gpinet_ros.ros.conversions import xyz_to_cloud

    scans = [read_points(f) for f in files]
    clouds = [xyz_to_cloud(s, 'velodyne') for s in scans]
    print(f'KITTI clip: {len(scans)} scans from {data} ({len(scans[0])} points each); '
          f'params {params}')
    paths: dict = {}
    try:
        (poses,), (latencies,), code = run_node(args, clouds, params, paths=paths)
    except RuntimeError as exc:
        return fail('gpinet-demo', str(exc), code=1)
    icp = _icp_baseline(scans)
    print('\nErrors against the reference poses (not ground truth); latency = publish -> '
          'odometry received')
    print(f'{"pair":>6} | {"node RE deg":>11} {"TE m":>7} {"latency ms":>10} {"path":>9} | '
          f'{"p2plane ICP RE deg":>18} {"TE m":>7} {"time ms":>8} | within bound')
    ok_all, T_ref_total = True, np.eye(4)
    for j in range(1, len(scans)):
        T_ref = np.array(ref[f'{j}_to_{j - 1}'])
        T_ref_total = T_ref_total @ T_ref
        re_i, te_i = pose_errors(icp[j - 1][0], T_ref)
        if j in poses and j - 1 in poses:
            re, te = pose_errors(invert(poses[j - 1]) @ poses[j], T_ref)
            ok = re <= args.max_rot_deg and te <= args.max_trans_m
            node_txt = (f'{re:11.3f} {te:7.3f} {1e3 * latencies[j]:10.0f} '
                        f'{paths.get((0, j), "?"):>9}')
        else:
            ok, node_txt = False, f'{"missing":>11} {"":7} {"":10} {paths.get((0, j), "?"):>9}'
        ok_all &= ok
        print(f'{j:>2}->{j - 1:<2} | {node_txt} | {re_i:18.3f} {te_i:7.3f} '
              f'{1e3 * icp[j - 1][1]:8.0f} | {"yes" if ok else "NO"}')
    last = len(scans) - 1
    if last in poses and 0 in poses:
        re, te = pose_errors(invert(poses[0]) @ poses[last], T_ref_total)
        print(f'final (scan {last} in scan 0): RE {re:.3f} deg, TE {te:.3f} m over '
              f'{np.linalg.norm(T_ref_total[:3, 3]):.2f} m of reference travel')
    served = ', '.join(f'scan {i}: {paths[0, i]}' for i in range(len(scans)) if (0, i) in paths)
    print(f'path that served each scan (track = VGICP + verification, global = FPFH + NSM): '
          f'{served or "not reported"}')
    if latencies:
        pair_lat = [v for k, v in latencies.items() if k > 0] or list(latencies.values())
        print(f'latency: median {1e3 * np.median(pair_lat):.0f} ms, max '
              f'{1e3 * max(pair_lat):.0f} ms over {len(pair_lat)} pairs (first scan excluded: '
              'features only)')
    print(f'node exit code {code}; bound {args.max_rot_deg} deg / {args.max_trans_m} m: '
          f'{"PASS" if ok_all else "FAIL"}')
    return 0 if ok_all and code == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
