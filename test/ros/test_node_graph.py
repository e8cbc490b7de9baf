"""Issue 27 items 2-4: the node (its own process, odometry config) and the rest of the graph.

Item 3: a message of another type on its input topic is named in the log (once) and on
/diagnostics instead of "waiting for input". Item 4: `ros2 param load` of the shipped params
file (SetParameters with every value of it) succeeds quietly for the unchanged read-only ones.
Item 2: without tf2_ros, base_frame's transform is read from /tf_static directly (needs the
tf2_msgs message package, absent from the PyPI wheels: skipped there, and the node says so).
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, log_lines, Probe, REPO,  # noqa: E402
                         reliable_qos, RESULT_TIMEOUT, serve_probe, START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PARAMS = REPO / 'config' / 'odometry.yaml'
NAME = 'gpinet_register'


@pytest.fixture(scope='module')
def odom_node(ros_context, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from gpinet_ros.ros.process import installed_executable, node_command, start_node

    log = tmp_path_factory.mktemp('graph') / 'node.log'
    proc = start_node(node_command(PARAMS, {'qos.reliable': True},
                                   executable=installed_executable()), log_path=log)
    probe = Probe('graph_probe')
    probe.odom = probe.collect(Odometry, 'odometry', reliable_qos(50))
    probe.diags = probe.collect(DiagnosticArray, '/diagnostics')
    probe.points = probe.node.create_publisher(PointCloud2, 'points', reliable_qos())
    yield from serve_probe(proc, probe, log, lambda: probe.points.get_subscription_count() and any(
        diagnostics_values(m, NAME) for m in probe.diags), 'the node')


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


def _has_tf2_msgs(env=None) -> bool:
    """Whether a process with ``env`` can import tf2_msgs (the test process: env None)."""
    import subprocess
    import sys

    if env is None:
        try:
            import tf2_msgs.msg  # noqa: F401
        except ImportError:
            return False
        return True
    return subprocess.run([sys.executable, '-c', 'import tf2_msgs.msg'], env=env,
                          capture_output=True, timeout=120).returncode == 0


@pytest.fixture(scope='module')
def tf2_env(tmp_path_factory):
    """An environment whose processes have tf2_msgs: the system's, else one built here."""
    import os
    import subprocess

    from build_tf2_msgs import build

    env = dict(os.environ)
    if _has_tf2_msgs(env):
        return env
    try:
        prefix = build(tmp_path_factory.mktemp('tf2_msgs'))
    except (ImportError, OSError, subprocess.CalledProcessError) as exc:
        detail = getattr(exc, 'stderr', '') or exc
        pytest.skip(f'no tf2_msgs and it could not be built here: {str(detail)[-300:]}')
    env['PYTHONPATH'] = os.pathsep.join(x for x in (str(prefix / 'python'),
                                                    env.get('PYTHONPATH')) if x)
    # rosidl_typesupport_c finds the type support library on LD_LIBRARY_PATH at run time
    env['LD_LIBRARY_PATH'] = os.pathsep.join(x for x in (str(prefix / 'lib'),
                                                         env.get('LD_LIBRARY_PATH')) if x)
    assert _has_tf2_msgs(env), 'the tf2_msgs built does not import'
    return env


def test_without_tf2_msgs_the_node_says_why_it_assumes_identity(odom_node, kitti_scans):
    """Item 2 where neither tf2_ros nor tf2_msgs exists (the PyPI wheels): /tf_static cannot
    be read at all (no type support); the node says so once and uses identity."""
    from rclpy.parameter import Parameter

    from gpinet_ros.ros.conversions import ns_to_stamp, xyz_to_cloud

    if _has_tf2_msgs():
        pytest.skip('tf2_msgs is installed: the node can read /tf_static')
    assert all(r.successful for r in _set(odom_node, [Parameter('base_frame', value='bl0')]))
    odom_node.points.publish(xyz_to_cloud(kitti_scans[0][0], 'velodyne', ns_to_stamp(10**18)))
    values = _status(odom_node, lambda v: 'bl0' in v.get('frames', ''), 'the frames note')
    assert 'neither tf2_ros nor tf2_msgs is installed' in values['frames']
    assert len(log_lines(odom_node.log, 'neither tf2_ros', level='WARN')) == 1
    _set(odom_node, [Parameter('base_frame', value='')])


# A static transform publisher (as `ros2 run tf2_ros static_transform_publisher` is):
# argv: parent child 'x y z roll pitch yaw'; publishes once, latched, until SIGINT.
STATIC_TF = '''
import sys
import rclpy
from rclpy.executors import ExternalShutdownException
from tf2_msgs.msg import TFMessage
from gpinet_ros.ros.conversions import matrix_to_transform, ns_to_stamp
from gpinet_ros.ros.frames import TF_STATIC_QOS
from gpinet_ros.ros.node_config import pose_matrix
rclpy.init()
node = rclpy.create_node('static_tf_publisher')
pub = node.create_publisher(TFMessage, '/tf_static', TF_STATIC_QOS)
pub.publish(TFMessage(transforms=[matrix_to_transform(pose_matrix(sys.argv[3]), ns_to_stamp(0),
                                                      sys.argv[1], sys.argv[2])]))
print('published', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


def test_tf_static_is_read_without_tf2_ros(ros_context, tf2_env, kitti_scans, tmp_path):
    """Item 2: base_link -> velodyne on /tf_static from another process (latched: published
    before the node starts) gives odometry of base_link, T_bs * T_sensor * T_bs^-1, not the
    sensor's motion. Its own node (/tf_reader/gpinet_register) started with tf2_msgs."""
    import sys
    import time

    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from gpinet_ros.core.geometry import invert, pose_errors
    from gpinet_ros.ros.conversions import ns_to_stamp, stamp_to_ns, transform_to_matrix
    from gpinet_ros.ros.conversions import xyz_to_cloud
    from gpinet_ros.ros.node_config import pose_matrix
    from gpinet_ros.ros.process import installed_executable, node_command, start_node
    from gpinet_ros.ros.process import stop_node

    if _has_tf2_ros(tf2_env):
        pytest.skip('tf2_ros is installed: the node uses it, not its own /tf_static reader')
    scans, ref = kitti_scans
    pose = '1.2 0.0 1.7 0.0 0.05 0.3'
    T_bs = pose_matrix(pose)
    static = start_node([sys.executable, '-c', STATIC_TF, 'base_link', 'velodyne', pose],
                        env=tf2_env, log_path=tmp_path / 'static.log')
    node = None
    probe = Probe('tf_static_probe')
    try:
        probe.spin_until(lambda: static.poll() is not None or 'published' in (
            tmp_path / 'static.log').read_text(), START_TIMEOUT, 'the static publisher')
        assert static.poll() is None, (tmp_path / 'static.log').read_text()
        log = tmp_path / 'node.log'
        node = start_node(node_command(PARAMS, {'qos.reliable': True, 'base_frame': 'base_link'},
                                       executable=installed_executable(),
                                       remaps={'__ns': '/tf_reader'}), env=tf2_env, log_path=log)
        odom = probe.collect(Odometry, '/tf_reader/odometry', reliable_qos(50))
        diags = probe.collect(DiagnosticArray, '/diagnostics')
        points = probe.node.create_publisher(PointCloud2, '/tf_reader/points', reliable_qos())
        probe.spin_until(lambda: node.poll() is not None or (
            points.get_subscription_count() and any(diagnostics_values(
                m, 'tf_reader/gpinet_register') for m in diags)), START_TIMEOUT, 'the node')
        assert node.poll() is None, log.read_text()[-2000:]

        def odom_at(xyz, ns, timeout=RESULT_TIMEOUT):
            points.publish(xyz_to_cloud(xyz, 'velodyne', ns_to_stamp(ns)))
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                probe.spin_for(0.1)
                got = next((m for m in odom if stamp_to_ns(m.header.stamp) == ns), None)
                if got is not None:
                    return got
            return None

        # matched is not delivered yet: a scan before the transform gets no odometry (the
        # node says so on /diagnostics); the same scan again is a zero motion for the tracker
        first = next((m for m in (odom_at(scans[0], 10**18 + k * 10**7, 5.0)
                                  for k in range(10)) if m), None)
        assert first is not None, 'no odometry within 10 scans: /tf_static not read'
        second = odom_at(scans[1], stamp_to_ns(first.header.stamp) + 10**8)
        assert second is not None, log.read_text()[-2000:]
        assert (second.header.frame_id, second.child_frame_id) == ('odom', 'base_link')
        assert np.allclose(transform_to_matrix(first.pose.pose), np.eye(4), atol=1e-3)
        expected = T_bs @ ref['1_to_0'] @ invert(T_bs)
        re, te = pose_errors(transform_to_matrix(second.pose.pose), expected)
        assert re < 0.5 and te < 0.15, (re, te)
        assert pose_errors(ref['1_to_0'], expected)[1] > 0.15    # the sensor's motion: wrong
        info = log_lines(log, 'from /tf_static', level='INFO')
        assert len(info) == 1 and "'velodyne' -> 'base_link'" in info[0], info
    finally:
        probe.node.destroy_node()
        codes = [stop_node(p) for p in (node, static) if p is not None]
    assert codes == [0] * len(codes), codes


def _has_tf2_ros(env) -> bool:
    import subprocess
    import sys

    return subprocess.run([sys.executable, '-c', 'import tf2_ros'], env=env,
                          capture_output=True, timeout=120).returncode == 0
