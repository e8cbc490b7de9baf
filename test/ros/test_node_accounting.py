"""register_node (odometry, config/odometry_auto.yaml) in its own process accounts for every
scan it receives, in every /diagnostics message, also when ~/reset discards a pending scan:
received = processed + skipped + errors + stale + dropped + discarded_by_reset + pending +
in_progress (gpinet_ros/ros/node.py)."""

import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, Probe, REPO, reliable_qos,  # noqa: E402
                         RESULT_TIMEOUT, START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BUCKETS = ('processed', 'skipped', 'errors', 'stale', 'dropped', 'discarded_by_reset',
           'pending', 'in_progress')
BURST = 4           # scans per round, under the input queue depth (5): none lost in transport
ROUNDS = 5          # at most, until a reset has found a scan pending


def _unaccounted(values: dict) -> int:
    return int(values['received']) - sum(int(values[k]) for k in BUCKETS)


def test_every_scan_in_one_bucket_across_resets(ros_context, kitti_scans, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import Trigger

    from gpinet_ros.ros.conversions import ns_to_stamp, xyz_to_cloud
    from gpinet_ros.ros.process import node_command, start_node, stop_node

    scans, _ = kitti_scans
    log = tmp_path / 'node.log'
    proc = start_node(node_command(REPO / 'config' / 'odometry_auto.yaml', {
        'qos.reliable': True, 'markers.enabled': False, 'diagnostics_period': 0.1}),
        log_path=log)
    probe = Probe('accounting_probe')
    try:
        pub = probe.node.create_publisher(PointCloud2, 'points', reliable_qos())
        diags = probe.collect(DiagnosticArray, '/diagnostics')
        reset = probe.node.create_client(Trigger, 'gpinet_register/reset')
        probe.spin_until(lambda: proc.poll() is not None or (
            pub.get_subscription_count() and reset.service_is_ready()), START_TIMEOUT,
            'node discovery')
        assert proc.poll() is None, log.read_text()[-2000:]

        def latest():
            return next((v for v in map(diagnostics_values, reversed(diags)) if v), {})

        sent, messages = 0, []
        for _ in range(ROUNDS):
            seen = len(diags)
            for k in range(BURST):                  # faster than the worker: one waits
                sent += 1
                pub.publish(xyz_to_cloud(scans[k], 'velodyne', ns_to_stamp(10**12 + sent
                                                                           * 10**8)))
            probe.spin_until(lambda: any(diagnostics_values(d).get('pending') == '1'
                                         for d in diags[seen:]), RESULT_TIMEOUT,
                             'a scan pending')
            answer = probe.call(reset, Trigger.Request())
            assert answer.success, answer.message
            values = probe.spin_until(lambda: (lambda v: v if v and int(v['received']) == sent
                                               and v['pending'] == v['in_progress'] == '0'
                                               else None)(latest()), RESULT_TIMEOUT,
                                      'the node idle with every scan received')
            messages.append(answer.message)
            if int(values['discarded_by_reset']):
                break
        assert int(values['discarded_by_reset']) >= 1, (messages, values)
        assert any('1 pending input discarded' in m for m in messages), messages
        assert int(values['errors']) == 0, values
        # every snapshot, also those taken while a scan was pending or in progress
        reports = [v for v in map(diagnostics_values, diags) if v]
        assert reports and all(_unaccounted(v) == 0 for v in reports), next(
            v for v in reports if _unaccounted(v))
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, log.read_text()[-3000:]
