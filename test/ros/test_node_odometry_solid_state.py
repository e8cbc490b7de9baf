"""register_node (odometry, the default config/odometry_auto.yaml, nothing tuned) in its own
process on a synthetic solid-state LiDAR sequence (issue 26: ~5k points per scan, 70 deg field
of view, 0.5 s between scans): every scan is published, and every published step is within
1 deg / 0.15 m of the ground truth. The free-space test runs, from the sensor model measured on
the stream's first scan."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, Probe, REPO, reliable_qos,  # noqa: E402
                         RESULT_TIMEOUT, START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
SCANS = 20


def test_solid_state_sequence_every_scan_published(ros_context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from gpinet_ros.core.geometry import invert, pose_errors
    from gpinet_ros.learning.synthetic.sequences import street_solid
    from gpinet_ros.ros.conversions import (ns_to_stamp, stamp_to_ns, transform_to_matrix,
                                            xyz_to_cloud)
    from gpinet_ros.ros.process import node_command, start_node, stop_node

    seq = street_solid(seed=0, scans=SCANS)
    log = tmp_path / 'node.log'
    proc = start_node(node_command(REPO / 'config' / 'odometry_auto.yaml',
                                   {'qos.reliable': True}),
                      log_path=log)
    probe = Probe('solid_state_probe')
    try:
        pub = probe.node.create_publisher(PointCloud2, 'points', reliable_qos())
        odom = probe.collect(Odometry, 'odometry', reliable_qos())
        diags = probe.collect(DiagnosticArray, '/diagnostics')
        probe.spin_until(lambda: proc.poll() is not None or pub.get_subscription_count(),
                         START_TIMEOUT, 'node discovery')
        assert proc.poll() is None, log.read_text()[-2000:]
        poses, paths = [], []
        for k, (scan, t) in enumerate(zip(seq.scans, seq.stamps)):
            stamp = int((500.0 + t) * 1e9)
            pub.publish(xyz_to_cloud(scan.astype(np.float32), 'livox', ns_to_stamp(stamp)))

            def report(stamp=stamp):
                for d in reversed(diags):
                    v = diagnostics_values(d)
                    if v.get('stamp_ns') == str(stamp) and 'odometry_path' in v:
                        return v
                return None

            values = probe.spin_until(report, RESULT_TIMEOUT, f'report of scan {k}')
            paths.append(values['odometry_path'])
            assert values['odometry_path'] != 'failed', (k, values['message'])
            msg = probe.spin_until(lambda stamp=stamp: next(
                (m for m in odom if stamp_to_ns(m.header.stamp) == stamp), None), 10.0,
                f'odometry of scan {k}')
            poses.append(transform_to_matrix(msg.pose.pose))
        truth = seq.relative()
        for k in range(1, SCANS):
            re, te = pose_errors(invert(poses[k - 1]) @ poses[k], truth[k - 1])
            assert re < 1.0 and te < 0.15, (k, paths[k], re, te)
        assert paths.count('track') >= SCANS // 2, paths     # tracking, not a global step each
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, log.read_text()[-3000:]
