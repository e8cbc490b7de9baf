"""register_node in odometry mode and as an installed executable, each in its own process."""

import glob
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, Probe, record_row, REPO,  # noqa: E402
                         reliable_qos, RESULT_TIMEOUT, START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
INSTALLED = REPO / 'install' / 'gpinet_ros' / 'lib' / 'gpinet_ros' / 'register_node'


def _start(probe_name, cmd, log, env=None):
    from gpinet_ros.ros.process import start_node

    proc = start_node(cmd, env=env, log_path=log)
    return proc, Probe(probe_name)


def test_demo_odometry_on_the_clip_within_bound(tmp_path):
    """The `make demo` job: every pair within 0.5 deg / 0.15 m of the reference poses."""
    out = subprocess.run([sys.executable, '-m', 'gpinet_ros.demo', '--module', '--log',
                          str(tmp_path / 'node.log')], cwd=REPO, capture_output=True, text=True,
                         timeout=600, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert out.returncode == 0, out.stdout + out.stderr + (tmp_path / 'node.log').read_text()
    assert 'PASS' in out.stdout and 'reference' in out.stdout
    assert 'ground truth' not in out.stdout.replace('not ground truth', '')


def test_odometry_messages_reset_and_stale_stamps(ros_context, kitti_scans, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import Trigger

    from gpinet_ros.core.geometry import pose_errors
    from gpinet_ros.ros.conversions import (ns_to_stamp, stamp_to_ns, transform_to_matrix,
                                            xyz_to_cloud)
    from gpinet_ros.ros.process import node_command, stop_node

    scans, ref = kitti_scans
    cmd = node_command(REPO / 'config' / 'odometry.yaml', {'qos.reliable': True})
    proc, probe = _start('odom_probe', cmd, tmp_path / 'node.log')
    try:
        pub = probe.node.create_publisher(PointCloud2, 'points', reliable_qos())
        odom = probe.collect(Odometry, 'odometry', reliable_qos())
        diags = probe.collect(DiagnosticArray, '/diagnostics')
        probe.spin_until(lambda: proc.poll() is not None or pub.get_subscription_count(),
                         START_TIMEOUT, 'node discovery')
        assert proc.poll() is None

        def send(i, stamp_s):
            cloud = xyz_to_cloud(scans[i], 'velodyne', ns_to_stamp(int(stamp_s * 1e9)))
            pub.publish(cloud)
            return int(stamp_s * 1e9)

        def odom_at(stamp):
            return probe.spin_until(lambda: next((m for m in odom if stamp_to_ns(
                m.header.stamp) == stamp), None), RESULT_TIMEOUT, f'odometry at {stamp}')

        first = odom_at(send(0, 100.0))
        assert np.allclose(transform_to_matrix(first.pose.pose), np.eye(4))
        second = odom_at(send(1, 100.1))
        assert (second.header.frame_id, second.child_frame_id) == ('odom', 'velodyne')
        re, te = pose_errors(transform_to_matrix(second.pose.pose), ref['1_to_0'])
        assert re < 0.5 and te < 0.15, (re, te)
        cov = np.array(second.pose.covariance).reshape(6, 6)
        assert (np.diag(cov) > 0).all() and np.allclose(cov, cov.T)
        assert second.twist.twist.linear.x > 1.0          # ~0.68 m in 0.1 s, forward
        # covariances from the ICP Hessian: the twist's is the step's over dt^2
        twist_cov = np.array(second.twist.covariance).reshape(6, 6)
        assert (np.diag(twist_cov) > 0).all() and np.allclose(twist_cov, twist_cov.T)
        # first step: the pose's covariance is the step's, turned from the scan's axes to odom's
        R = np.kron(np.eye(2), transform_to_matrix(second.pose.pose)[:3, :3])
        assert np.allclose(R @ (twist_cov * 0.1 ** 2) @ R.T, cov, rtol=1e-3, atol=1e-12)
        # a stale stamp is dropped and counted
        n = len(odom)
        send(2, 100.05)
        probe.spin_until(lambda: diags and int(diagnostics_values(diags[-1]).get('stale', 0)),
                         RESULT_TIMEOUT, 'stale count')
        assert len(odom) == n
        # reset: the trajectory restarts at the identity
        client = probe.node.create_client(Trigger, 'gpinet_register/reset')
        res = probe.call(client, Trigger.Request())
        assert res.success and 'reset' in res.message
        again = odom_at(send(2, 100.2))
        assert np.allclose(transform_to_matrix(again.pose.pose), np.eye(4))
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, (tmp_path / 'node.log').read_text()[-3000:]


@pytest.mark.parametrize('label, args, expect', [
    ('unknown profile', ['-p', 'profile:=underwater'], 'profile'),
    ('out of range', ['-p', 'nsm.inlier_threshold:=-1.0'], 'nsm.inlier_threshold'),
    ('wrong type: string for an integer', ['-p', 'nsm.k1:=abc'], 'nsm.k1'),
])
def test_bad_parameters_refuse_to_start_with_one_line(tmp_path, label, args, expect):
    from gpinet_ros.ros.process import node_command

    cmd = node_command(REPO / 'config' / 'indoor.yaml') + args
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert out.returncode == 1
    lines = [x for x in (out.stdout + out.stderr).splitlines() if 'cannot start' in x]
    assert len(lines) == 1 and expect in lines[0], out.stdout + out.stderr
    assert 'Traceback' not in out.stdout + out.stderr
    record_row('parameters', f'startup, {label}: {args[1]}', 'refuses to start: one line, exit 1',
               f'exit 1: {lines[0].split("]: ", 1)[-1]}')


@pytest.mark.parametrize('label', ['missing', 'malformed YAML', 'a directory'])
def test_unreadable_params_file_fails_cleanly(tmp_path, label):
    path = {'missing': tmp_path / 'nope.yaml', 'malformed YAML': tmp_path / 'bad.yaml',
            'a directory': tmp_path}[label]
    if label == 'malformed YAML':
        path.write_text('gpinet_register: {ros__parameters: [\n')
    cmd = [sys.executable, '-m', 'gpinet_ros.ros.node', '--ros-args', '--params-file',
           str(path)]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert out.returncode == 1 and 'Traceback' not in out.stderr, out.stderr
    # a missing file or a directory is refused before rcl starts, a malformed one by rcl
    lines = [x for x in out.stderr.splitlines()
             if 'cannot initialise ROS' in x or 'no such readable file' in x]
    assert len(lines) == 1, out.stderr
    record_row('parameters', f'params file {label}', 'refuses to start: one clear line, exit 1',
               'exit 1: ' + lines[0].replace(str(tmp_path), '<tmp>').split(', at ')[0])


@pytest.mark.skipif(not INSTALLED.exists(), reason='no colcon install (run colcon build)')
def test_colcon_installed_executable_starts(ros_context, tmp_path):
    from gpinet_ros.ros.process import node_command, stop_node

    prefix = REPO / 'install' / 'gpinet_ros'
    site = glob.glob(str(prefix / 'lib' / 'python3*' / 'site-packages'))
    env = dict(os.environ, AMENT_PREFIX_PATH=os.pathsep.join(
        [str(prefix), os.environ.get('AMENT_PREFIX_PATH', '')]),
        PYTHONPATH=os.pathsep.join(site))
    params = prefix / 'share' / 'gpinet_ros' / 'config' / 'outdoor.yaml'
    proc, probe = _start('installed_probe', node_command(params, executable=INSTALLED),
                         tmp_path / 'node.log', env=env)
    try:
        probe.spin_until(lambda: proc.poll() is not None or (
            'gpinet_register' in probe.node.get_node_names()
            and probe.node.count_subscribers('source_points')), START_TIMEOUT,
            'the installed node')
        assert proc.poll() is None, (tmp_path / 'node.log').read_text()
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, (tmp_path / 'node.log').read_text()[-3000:]
