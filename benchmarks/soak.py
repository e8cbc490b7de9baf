"""Soak test of register_node (a command, not a CI test): sustained 10 Hz input for minutes.

    python -m benchmarks.soak [--mode pair|odometry] [--minutes 10] [--rate 10]
                              [--points 120000] [--warmup 60]

pair (default): the node with config/outdoor.yaml, the bundled KITTI scans resampled to
``--points`` points on both inputs (source = scan i, target = scan i-1, same stamp).
odometry: the node with config/odometry_auto.yaml (the product's default: profile auto, its
default local map), fed the synthetic 16-beam street sequence (learning/synthetic/sequences.py,
120 scans at 10 Hz) over and over with stamps at ``--rate`` Hz, the node's reset service called
before each new pass (the street is no loop: the next pass starts a new trajectory at the
origin), once the node is idle with every scan of the pass received (or none more arrived for
a second: the rest were lost in transport).
Publishes at ``--rate`` Hz for ``--minutes`` (or ``--duration`` seconds) and samples once a
second the node's resident memory (psutil) and its pending / dropped counts (/diagnostics).
Prints the end-to-end latency percentiles (publish -> result received), the node's own
latency, the counts and RSS after warm-up vs at the end. Exit code 0 when RSS stays within 10%
of its post-warm-up value, the pending queue never exceeds one job, results were published,
and (odometry) no worker error occurred and every scan sent is in exactly one bucket: lost in
transport (sent minus the node's ``received``, counted here) or, on the node's side, one of
its /diagnostics buckets (processed: published or failed; skipped, errors, stale, dropped
newest-wins, discarded_by_reset, pending, in_progress; gpinet_ros/ros/node.py); 1 otherwise.
The node's stamp-gap estimate of the inputs lost (inputs_missed) is printed beside the count.
Needs the ROS environment (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, AMENT_PREFIX_PATH, a
ROS_DOMAIN_ID of its own).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _scans(points: int, seed: int = 0) -> list[np.ndarray]:
    from gpinet_ros.core.io import read_points

    rng = np.random.default_rng(seed)
    out = []
    for path in sorted((REPO / 'data' / 'kitti_clip' / 'velodyne').glob('*.bin')):
        xyz = read_points(path)
        idx = rng.choice(len(xyz), points, replace=len(xyz) < points)
        out.append(xyz[idx])
    return out


def _street() -> list[np.ndarray]:
    """The synthetic 16-beam street scans (float32, as a driver publishes them)."""
    from gpinet_ros.learning.synthetic.sequences import street16

    return [s.astype(np.float32) for s in street16().scans]


# where the node says each scan it received went (odometry mode, gpinet_ros/ros/node.py)
NODE_BUCKETS = ('processed', 'skipped', 'errors', 'stale', 'dropped', 'discarded_by_reset',
                'pending', 'in_progress')


def _idle(diag: dict) -> bool:
    """The node's last /diagnostics: every scan it received handled, none waiting."""
    return (bool(diag) and diag.get('pending') == '0' and diag.get('in_progress') == '0'
            and int(diag['received']) == sum(int(diag.get(k, 0)) for k in NODE_BUCKETS))


def _wait_idle(spin, diag: dict, sent: int, quiet_s: float, limit_s: float) -> None:
    """Spin until the node is idle with all ``sent`` scans received, or idle with no new scan
    for ``quiet_s`` (the rest are lost in transport), or ``limit_s`` passed."""
    start = time.monotonic()
    last, since = None, start
    while time.monotonic() - start < limit_s:
        received = diag.get('received')
        if received != last:
            last, since = received, time.monotonic()
        if _idle(diag) and (int(received) >= sent or time.monotonic() - since >= quiet_s):
            return
        spin()


def _percentiles(values: list[float]) -> str:
    if not values:
        return 'n/a'
    p = np.percentile(values, [50, 90, 99])
    return f'p50 {p[0]:.0f} ms, p90 {p[1]:.0f} ms, p99 {p[2]:.0f} ms, max {max(values):.0f} ms'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--mode', choices=('pair', 'odometry'), default='pair')
    ap.add_argument('--duration', type=float, default=600.0, help='seconds of publishing')
    ap.add_argument('--minutes', type=float, default=0.0,
                    help='minutes of publishing (overrides --duration)')
    ap.add_argument('--rate', type=float, default=10.0, help='pairs per second')
    ap.add_argument('--points', type=int, default=120_000, help='points per cloud')
    ap.add_argument('--warmup', type=float, default=60.0,
                    help='seconds before the RSS baseline is taken')
    ap.add_argument('--params', default='', help='node params file (default: config/'
                    'outdoor.yaml for pair, config/odometry_auto.yaml for odometry)')
    ap.add_argument('--log', default='', help='node log file (default: a temporary file)')
    ap.add_argument('--json', default='', help='write the figures to this JSON file')
    args = ap.parse_args(argv)
    if args.minutes:
        args.duration = 60.0 * args.minutes
    odometry = args.mode == 'odometry'
    args.params = args.params or str(
        REPO / 'config' / ('odometry_auto.yaml' if odometry else 'outdoor.yaml'))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('AMENT_PREFIX_PATH', os.environ.get('VIRTUAL_ENV', ''))
    os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

    import psutil
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import Trigger

    from gpinet_ros.ros.conversions import ns_to_stamp, stamp_to_ns, xyz_to_cloud
    from gpinet_ros.ros.process import node_command, start_node, stop_node

    scans = _street() if odometry else _scans(args.points)
    clouds = [xyz_to_cloud(s, 'velodyne') for s in scans]
    log = args.log or f'/tmp/gpinet_soak_{os.getpid()}.log'
    proc = start_node(node_command(args.params, {'qos.reliable': True,
                                                 'markers.enabled': False}), log_path=log)
    rclpy.init()
    probe = rclpy.create_node('gpinet_soak')
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    src_pub = probe.create_publisher(PointCloud2, 'points' if odometry else 'source_points', qos)
    tgt_pub = src_pub if odometry else probe.create_publisher(PointCloud2, 'target_points', qos)
    sent: dict[int, float] = {}
    latencies: list[float] = []
    diag: dict[str, str] = {}
    node_latency: list[float] = []

    def on_transform(msg):
        t = sent.get(stamp_to_ns(msg.header.stamp))
        if t is not None:
            latencies.append(1e3 * (time.monotonic() - t))

    def on_diag(msg):
        for s in msg.status:
            if s.name.startswith('gpinet_register'):
                values = {kv.key: kv.value for kv in s.values}
                if 'latency_ms' in values and values.get('stamp_ns') != diag.get('stamp_ns'):
                    node_latency.append(float(values['latency_ms']))
                diag.clear()
                diag.update(values, message=s.message)

    if odometry:
        probe.create_subscription(Odometry, 'odometry', on_transform, qos)
    else:
        probe.create_subscription(TransformStamped, 'transform', on_transform, 10)
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    reset = probe.create_client(Trigger, 'gpinet_register/reset') if odometry else None
    resets = 0
    ps = psutil.Process(proc.pid)
    samples: list[tuple[float, float, int, int]] = []     # (t, rss MiB, pending, dropped)
    code = 1
    try:
        deadline = time.monotonic() + 120
        while not (src_pub.get_subscription_count() and tgt_pub.get_subscription_count()):
            if proc.poll() is not None or time.monotonic() > deadline:
                print(f'node did not come up; see {log}', file=sys.stderr)
                return 1
            rclpy.spin_once(probe, timeout_sec=0.1)
        what = (f'street scans ({len(scans)} per pass)' if odometry
                else f'{args.points}-point pairs')
        print(f'node up (pid {proc.pid}); publishing {what} at {args.rate:g} Hz for '
              f'{args.duration:g} s', flush=True)
        t0 = time.monotonic()
        period, i, next_pub, next_sample = 1.0 / args.rate, 0, t0, t0
        while time.monotonic() - t0 < args.duration:
            now = time.monotonic()
            if now >= next_pub:
                if reset is not None and i and i % len(clouds) == 0:     # a new pass
                    # the node done with the last pass first (a reset discards a pending
                    # scan: counted, but the pass would lose its end)
                    _wait_idle(lambda: rclpy.spin_once(probe, timeout_sec=0.05), diag, i,
                               quiet_s=1.0, limit_s=15.0)
                    future = reset.call_async(Trigger.Request())
                    until = time.monotonic() + 10.0
                    while not future.done() and time.monotonic() < until:
                        rclpy.spin_once(probe, timeout_sec=0.05)
                    resets += bool(future.done() and future.result().success)
                i += 1
                stamp = ns_to_stamp(int(1e9 * 1000 + i * period * 1e9))
                src, tgt = clouds[(i - odometry) % len(clouds)], clouds[(i - 1) % len(clouds)]
                src.header.stamp = tgt.header.stamp = stamp
                sent[stamp_to_ns(stamp)] = time.monotonic()
                if not odometry:
                    tgt_pub.publish(tgt)
                src_pub.publish(src)
                next_pub += period
                if next_pub < now - 1.0:           # the publisher itself fell behind: skip
                    next_pub = now
            if now >= next_sample:
                samples.append((now - t0, ps.memory_info().rss / 2 ** 20,
                                int(diag.get('pending', 0)), int(diag.get('dropped', 0))))
                next_sample += 1.0
                if int(now - t0) % 30 == 0:
                    s = samples[-1]
                    print(f'  t={s[0]:5.0f} s  rss {s[1]:7.1f} MiB  received '
                          f'{diag.get("received", 0)}  published {diag.get("published", 0)}  '
                          f'dropped {s[3]}  pending {s[2]}', flush=True)
            if proc.poll() is not None:
                print(f'node died (exit {proc.returncode}); see {log}', file=sys.stderr)
                return 1
            rclpy.spin_once(probe, timeout_sec=max(0.0, min(next_pub, next_sample)
                                                   - time.monotonic()))
        if odometry:                                 # the last scans handled and counted
            _wait_idle(lambda: rclpy.spin_once(probe, timeout_sec=0.1), diag, i,
                       quiet_s=5.0, limit_s=60.0)
        drain = time.monotonic() + 2.0               # the results of the last inputs
        while time.monotonic() < drain:
            rclpy.spin_once(probe, timeout_sec=0.1)
        samples.append((time.monotonic() - t0, ps.memory_info().rss / 2 ** 20,
                        int(diag.get('pending', 0)), int(diag.get('dropped', 0))))
        warm = [s for s in samples if s[0] >= min(args.warmup, args.duration / 2)]
        rss_warm, rss_end = warm[0][1], samples[-1][1]
        growth = 100.0 * (rss_end - rss_warm) / rss_warm
        max_pending = max(s[2] for s in samples)
        figures = {
            'duration_s': args.duration, 'rate_hz': args.rate, 'points': args.points,
            'pairs_sent': i, 'received_clouds': int(diag.get('received', 0)),
            'processed': int(diag.get('processed', 0)),
            'published': int(diag.get('published', 0)), 'results_received': len(latencies),
            'failed': int(diag.get('failed', 0)), 'errors': int(diag.get('errors', 0)),
            'dropped': int(diag.get('dropped', 0)), 'unpaired': int(diag.get('unpaired', 0)),
            'skipped': int(diag.get('skipped', 0)), 'stale': int(diag.get('stale', 0)),
            'pending_end': int(diag.get('pending', 0)),
            'in_progress_end': int(diag.get('in_progress', 0)),
            'discarded_by_reset': int(diag.get('discarded_by_reset', 0)),
            'inputs_missed': int(diag.get('inputs_missed', 0)),
            'resets': resets,
            'max_pending': max_pending, 'rss_after_warmup_mib': round(rss_warm, 1),
            'rss_end_mib': round(rss_end, 1), 'rss_max_mib': round(max(s[1] for s in samples), 1),
            'rss_growth_pct': round(growth, 2),
            'latency_e2e_ms': {k: round(float(np.percentile(latencies, q)), 1) for k, q in
                               (('p50', 50), ('p90', 90), ('p99', 99), ('max', 100))}
            if latencies else {},
            'latency_node_ms_p50': round(float(np.median(node_latency)), 1)
            if node_latency else None,
        }
        print(f'pairs sent {i}, clouds received {figures["received_clouds"]}, processed '
              f'{figures["processed"]}, published {figures["published"]} (results received '
              f'here {figures["results_received"]}), dropped (newest wins) '
              f'{figures["dropped"]}, failed {figures["failed"]}, errors {figures["errors"]}, '
              f'max pending {max_pending}')
        print(f'end-to-end latency: {_percentiles(latencies)}')
        print(f'RSS after {min(args.warmup, args.duration / 2):.0f} s warm-up {rss_warm:.1f} '
              f'MiB, at the end {rss_end:.1f} MiB ({growth:+.1f}%), max '
              f'{figures["rss_max_mib"]} MiB')
        ok = abs(growth) <= 10.0 and max_pending <= 1 and figures['published'] > 0
        rule = 'RSS flat within 10%, pending <= 1, results published'
        if odometry:
            received = figures['received_clouds']
            node_side = sum(int(diag.get(k, 0)) for k in NODE_BUCKETS)
            figures['lost_in_transport'] = i - received
            figures['unaccounted'] = received - node_side
            print(f'scans sent {i}: lost in transport {i - received} (sent - received; the '
                  f'node\'s stamp-gap estimate: {figures["inputs_missed"]}) + received '
                  f'{received} = processed {figures["processed"]} (published '
                  f'{figures["published"]}, failed {figures["failed"]}) + dropped '
                  f'{figures["dropped"]} + skipped {figures["skipped"]} + stale '
                  f'{figures["stale"]} + errors {figures["errors"]} + discarded by reset '
                  f'{figures["discarded_by_reset"]} + pending {figures["pending_end"]} + in '
                  f'progress {figures["in_progress_end"]} + {received - node_side} '
                  'unaccounted')
            ok = (ok and figures['errors'] == 0 and received == node_side
                  and 0 <= i - received)
            rule += ', no error, every scan served or counted'
        print('PASS' if ok else 'FAIL', f'({rule})')
        if args.json:
            Path(args.json).write_text(json.dumps(figures, indent=2) + '\n')
        code = 0 if ok else 1
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        stop_node(proc)
    return code


if __name__ == '__main__':
    sys.exit(main())
