"""Kidnap scenarios with register_node (odometry) in its own process: scans skipped, a pause,
a scan rotated 90 deg about z. One node serves all scenarios (reset in between). Every
published pose must match the reference within 0.5 deg / 0.15 m, the node must publish again
within one scan of the perturbation, and /diagnostics must name the path that served it."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, Probe, REPO, reliable_qos,  # noqa: E402
                         RESULT_TIMEOUT, START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _rot_z(deg):
    from gpinet_ros.core.geometry import axis_angle_matrix, make_transform

    return make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(deg)))


# (name, [(scan index, stamp offset s, yaw of the scan's points deg)])
SCENARIOS = [
    # two scans dropped once the spacing is known (the first spacing is the sensor's period:
    # a drop before it is indistinguishable from a slower sensor)
    ('skipped 1->4', [(0, 0.0, 0), (1, 0.1, 0), (4, 0.4, 0), (5, 0.5, 0)]),
    ('2 s pause', [(0, 0.0, 0), (1, 0.1, 0), (2, 0.2, 0), (3, 2.3, 0), (4, 2.4, 0)]),
    ('one scan rotated 90 deg', [(0, 0.0, 0), (1, 0.1, 0), (2, 0.2, 90), (3, 0.3, 0),
                                 (4, 0.4, 0)]),
]


@pytest.fixture(scope='module')
def kidnap_node(ros_context, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import Trigger

    from gpinet_ros.ros.process import node_command, start_node, stop_node

    log = tmp_path_factory.mktemp('kidnap') / 'node.log'
    proc = start_node(node_command(REPO / 'config' / 'odometry.yaml', {'qos.reliable': True}),
                      log_path=log)
    probe = Probe('kidnap_probe')
    probe.pub = probe.node.create_publisher(PointCloud2, 'points', reliable_qos())
    probe.odom = probe.collect(Odometry, 'odometry', reliable_qos())
    probe.diags = probe.collect(DiagnosticArray, '/diagnostics')
    try:
        probe.spin_until(lambda: proc.poll() is not None or (
            probe.pub.get_subscription_count() and probe.node.count_publishers('odometry')),
            START_TIMEOUT, 'node discovery')
        assert proc.poll() is None, log.read_text()[-2000:]
        # 'reset' or the node's private '~/reset', whichever this version advertises
        service = probe.spin_until(lambda: next(
            (n for n, _ in probe.node.get_service_names_and_types()
             if n.rsplit('/', 1)[-1] == 'reset'), None), START_TIMEOUT, 'the reset service')
        probe.reset = probe.node.create_client(Trigger, service)
        yield probe
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, f'exit code {code}\n{log.read_text()[-3000:]}'


@pytest.mark.parametrize('name, plan', SCENARIOS, ids=[s[0] for s in SCENARIOS])
def test_kidnap_recovers_within_one_scan(kidnap_node, kitti_scans, name, plan):
    from std_srvs.srv import Trigger

    from gpinet_ros.core.geometry import invert, pose_errors, transform_points
    from gpinet_ros.ros.conversions import (ns_to_stamp, stamp_to_ns, transform_to_matrix,
                                            xyz_to_cloud)

    probe = kidnap_node
    scans, ref = kitti_scans
    assert probe.call(probe.reset, Trigger.Request()).success
    base = 1000 + 100 * [s[0] for s in SCENARIOS].index(name)
    outcomes = []
    for idx, offset, yaw in plan:
        stamp = int((base + offset) * 1e9)
        points = transform_points(_rot_z(yaw), scans[idx])
        probe.pub.publish(xyz_to_cloud(points, 'velodyne', ns_to_stamp(stamp)))

        def report(stamp=stamp):
            for d in reversed(probe.diags):
                v = diagnostics_values(d)
                if v.get('stamp_ns') == str(stamp) and 'odometry_path' in v:
                    return v
            return None

        values = probe.spin_until(report, RESULT_TIMEOUT, f'{name}: report of scan {idx}')
        odom = probe.spin_until(lambda stamp=stamp: next(
            (m for m in probe.odom if stamp_to_ns(m.header.stamp) == stamp), None) or (
            values['odometry_path'] == 'failed'), 5.0, f'{name}: odometry of scan {idx}')
        outcomes.append((idx, yaw, values, odom if odom is not True else None))
    # every published pose is right (the rotated scan's pose includes its rotation)
    T_first = None
    for idx, yaw, values, odom in outcomes:
        if odom is None:
            assert 'nothing published' in values['message'], values
            continue
        T = transform_to_matrix(odom.pose.pose)
        if T_first is None:
            T_first = T
            assert np.allclose(T, np.eye(4)) and values['odometry_path'] == 'origin'
            continue
        T_ref = np.eye(4)
        for j in range(plan[0][0] + 1, idx + 1):
            T_ref = T_ref @ ref[f'{j}_to_{j - 1}']
        T_ref = T_ref @ invert(_rot_z(yaw))
        re, te = pose_errors(invert(T_first) @ T, T_ref)
        assert re < 0.5 and te < 0.15, (name, idx, values['odometry_path'], re, te)
    paths = [v['odometry_path'] for _, _, v, _ in outcomes]
    hit = next(i for i, (idx, yaw, _, _) in enumerate(outcomes) if yaw or (
        i and plan[i][1] - plan[i - 1][1] > 0.15))
    # recovered within one scan: the perturbed scan or the next one is published
    assert any(o[3] is not None for o in outcomes[hit:hit + 2]), paths
    assert 'recovered' in paths[hit:hit + 2], paths
    why = ' '.join(outcomes[i][2]['message'] for i in range(hit, min(hit + 2, len(outcomes))))
    assert any(w in why for w in ('gap', 'tracking', 'failed')), why
    assert paths[-1] in ('track', 'recovered'), paths
    for _, _, v, odom in outcomes[1:]:
        if odom is not None:
            cov = np.array(odom.pose.covariance).reshape(6, 6)
            assert (np.diag(cov) > 0).all() and np.allclose(cov, cov.T)
