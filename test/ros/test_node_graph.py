"""Issue 27 items 2-4: the node (its own process, odometry config) and the rest of the graph.

Item 3: a message of another type on its input topic is named in the log (once) and on
/diagnostics instead of "waiting for input". Item 4: `ros2 param load` of the shipped params
file (SetParameters with every value of it) succeeds quietly for the unchanged read-only ones.
Item 2: without tf2_ros, base_frame's transform is read from /tf_static directly (needs the
tf2_msgs message package, absent from the PyPI wheels: skipped there, and the node says so).
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, log_lines, Probe, REPO,  # noqa: E402
                         reliable_qos, RESULT_TIMEOUT, START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PARAMS = REPO / 'config' / 'odometry.yaml'
NAME = 'gpinet_register'


@pytest.fixture(scope='module')
def odom_node(ros_context, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from gpinet_ros.ros.process import installed_executable, node_command, start_node
    from gpinet_ros.ros.process import stop_node

    log = tmp_path_factory.mktemp('graph') / 'node.log'
    proc = start_node(node_command(PARAMS, {'qos.reliable': True},
                                   executable=installed_executable()), log_path=log)
    probe = Probe('graph_probe')
    probe.odom = probe.collect(Odometry, 'odometry', reliable_qos(50))
    probe.diags = probe.collect(DiagnosticArray, '/diagnostics')
    probe.points = probe.node.create_publisher(PointCloud2, 'points', reliable_qos())
    probe.proc, probe.log = proc, log
    try:
        probe.spin_until(lambda: proc.poll() is not None or (
            probe.points.get_subscription_count() and any(
                diagnostics_values(m, NAME) for m in probe.diags)), START_TIMEOUT, 'the node')
        assert proc.poll() is None, log.read_text()[-2000:]
        yield probe
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, f'exit code {code}\n{log.read_text()[-3000:]}'


def _status(probe, pred, what, timeout=RESULT_TIMEOUT):
    """The first status of the node received from now on that satisfies pred."""
    start = len(probe.diags)
    return probe.spin_until(lambda: next((v for v in (diagnostics_values(m, NAME) for m in
                                                      probe.diags[start:]) if v and pred(v)),
                                         None), timeout, what)


def _set(probe, params):
    from rcl_interfaces.srv import SetParameters

    client = probe.node.create_client(SetParameters, f'/{NAME}/set_parameters')
    req = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
    return probe.call(client, req).results


def test_input_topic_of_another_type_is_named(odom_node):
    """Item 3: std_msgs/String on `points` is never delivered; the node says so, once."""
    from rclpy.context import Context
    from std_msgs.msg import String

    ctx = Context()                 # another participant, as `ros2 topic pub` would be: Fast
    odom_node.rclpy.init(context=ctx)   # DDS refuses two types on one topic in one participant
    other = odom_node.rclpy.create_node('wrong_type_publisher', context=ctx)
    other.create_publisher(String, 'points', 10)
    try:
        values = _status(odom_node, lambda v: 'std_msgs/msg/String' in v['message'],
                         'the foreign type on /diagnostics')
        assert 'input /points carries std_msgs/msg/String, not sensor_msgs/msg/PointCloud2' \
            in values['message'] and values['level'] == b'\x01'               # WARN
        assert 'waiting for input' not in values['message']
        assert 'std_msgs/msg/String' in values['input_type']
        odom_node.spin_for(2.5)                         # a few more graph polls
        warns = log_lines(odom_node.log, 'std_msgs/msg/String', level='WARN')
        assert len(warns) == 1 and 'input /points carries' in warns[0], warns
    finally:
        other.destroy_node()
        ctx.try_shutdown()
    values = _status(odom_node, lambda v: 'input_type' not in v, 'the note to clear')
    assert values['message'] == 'waiting for input' and values['level'] == b'\x00'


def test_param_load_of_the_shipped_file_is_quiet(odom_node):
    """Item 4: `ros2 param load` printed 11 "failed: read-only" lines for this file."""
    from rclpy.parameter import Parameter

    from gpinet_ros.core.config import profile_config, read_params_file
    from gpinet_ros.ros.node_config import NodeConfig
    from gpinet_ros.ros.params import specs

    values = read_params_file(PARAMS)
    values['qos.reliable'] = True                       # the fixture's -p
    params = [Parameter(k, value=v) for k, v in values.items()]
    read_only = {s.name for s in specs(NodeConfig()) + specs(profile_config(values['profile']))
                 if s.read_only}
    assert {'mode', 'profile', 'qos.depth'} <= read_only <= set(values)
    odom_node.spin_for(0.5)                             # flush earlier parameter lines
    before = len(log_lines(odom_node.log, 'parameters updated'))
    results = _set(odom_node, params)
    failed = [(p.name, r.reason) for p, r in zip(params, results) if not r.successful]
    assert not failed, failed
    odom_node.spin_until(lambda: len(log_lines(odom_node.log, 'parameters updated')) > before,
                         10.0, 'the summary line')
    line, = log_lines(odom_node.log, 'parameters updated')[before:]
    assert f'parameters updated ({len(params) - len(read_only)})' in line, line
    for name in read_only:                              # quiet: not among the updates
        assert f' {name}=' not in line and f'({name}=' not in line, (name, line)
    assert 'read-only' not in odom_node.log.read_text()
    changed = _set(odom_node, [Parameter('qos.depth', value=values['qos.depth'] + 1),
                               Parameter('mode', value='pair')])
    assert not any(r.successful for r in changed)       # a real change is still refused
    assert all('read-only' in r.reason for r in changed), [r.reason for r in changed]


def _tf2_msgs():
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


def test_without_tf2_msgs_the_node_says_why_it_assumes_identity(odom_node, kitti_scans):
    """Item 2 where neither tf2_ros nor tf2_msgs exists (the PyPI wheels): /tf_static cannot
    be read at all (no type support); the node says so once and uses identity."""
    from rclpy.parameter import Parameter

    from gpinet_ros.ros.conversions import ns_to_stamp, xyz_to_cloud

    if _tf2_msgs() is not None:
        pytest.skip('tf2_msgs is installed: test_tf_static_is_read_without_tf2_ros covers it')
    assert all(r.successful for r in _set(odom_node, [Parameter('base_frame', value='bl0')]))
    odom_node.points.publish(xyz_to_cloud(kitti_scans[0][0], 'velodyne', ns_to_stamp(10**18)))
    values = _status(odom_node, lambda v: 'bl0' in v.get('frames', ''), 'the frames note')
    assert 'neither tf2_ros nor tf2_msgs is installed' in values['frames']
    assert len(log_lines(odom_node.log, 'neither tf2_ros', level='WARN')) == 1
    _set(odom_node, [Parameter('base_frame', value='')])


def test_tf_static_is_read_without_tf2_ros(odom_node, kitti_scans):
    """Item 2: base_link -> velodyne on /tf_static (latched: published before the node
    subscribes, as base_frame is set) gives odometry of base_link, T_bs * T_sensor * T_bs^-1,
    not the sensor's motion."""
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from gpinet_ros.core.geometry import invert, pose_errors
    from gpinet_ros.ros.conversions import (matrix_to_transform, ns_to_stamp, stamp_to_ns,
                                            transform_to_matrix, xyz_to_cloud)
    from gpinet_ros.ros.frames import TF_STATIC_QOS
    from gpinet_ros.ros.node_config import pose_matrix

    TFMessage = _tf2_msgs()
    if TFMessage is None:
        pytest.skip('tf2_msgs is not installed (not in the PyPI wheels): no /tf_static type')
    try:
        import tf2_ros  # noqa: F401
        pytest.skip('tf2_ros is installed: the node uses it, not its own /tf_static reader')
    except ImportError:
        pass
    scans, ref = kitti_scans
    T_bs = pose_matrix('1.2 0.0 1.7 0.0 0.05 0.3')
    static = odom_node.node.create_publisher(TFMessage, '/tf_static', TF_STATIC_QOS)
    stamp = ns_to_stamp(0)
    static.publish(TFMessage(transforms=[matrix_to_transform(T_bs, stamp, 'base_link',
                                                             'velodyne')]))
    assert all(r.successful for r in _set(odom_node, [
        Parameter('base_frame', value='base_link'), Parameter('sensor_to_base', value='')]))
    odom_node.call(odom_node.node.create_client(Trigger, f'/{NAME}/reset'), Trigger.Request())
    odom_node.spin_until(static.get_subscription_count, RESULT_TIMEOUT, "the node's reader")

    def odom_at(xyz, ns, timeout=RESULT_TIMEOUT):
        odom_node.points.publish(xyz_to_cloud(xyz, 'velodyne', ns_to_stamp(ns)))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            odom_node.spin_for(0.1)
            got = next((m for m in odom_node.odom if stamp_to_ns(m.header.stamp) == ns), None)
            if got is not None:
                return got
        return None

    # matched is not delivered yet: a scan before the transform gets no odometry (the node
    # says so on /diagnostics); the same scan again is a zero motion for the tracker
    ns = 2 * 10**18
    first = next((m for m in (odom_at(scans[0], ns + k * 10**7, 5.0) for k in range(10)) if m),
                 None)
    assert first is not None, 'no odometry within 10 scans of the transform on /tf_static'
    second = odom_at(scans[1], stamp_to_ns(first.header.stamp) + 10**8)
    assert second is not None, 'no odometry for the second scan'
    assert (second.header.frame_id, second.child_frame_id) == ('odom', 'base_link')
    assert np.allclose(transform_to_matrix(first.pose.pose), np.eye(4), atol=1e-3)
    expected = T_bs @ ref['1_to_0'] @ invert(T_bs)
    re, te = pose_errors(transform_to_matrix(second.pose.pose), expected)
    assert re < 0.5 and te < 0.15, (re, te)
    assert pose_errors(ref['1_to_0'], expected)[1] > 0.15    # the sensor's motion would fail
    info = log_lines(odom_node.log, 'from /tf_static', level='INFO')
    assert len(info) == 1 and "'velodyne' -> 'base_link'" in info[0], info
    odom_node.node.destroy_publisher(static)
    _set(odom_node, [Parameter('base_frame', value='')])
