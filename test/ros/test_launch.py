"""launch/register.launch.py through launch's LaunchService, where launch_ros is importable.

test_launch_args.py covers its argument resolution without launch_ros.

launch_ros is not on PyPI, so this is skipped on the wheel-only setup; on a ROS 2 install
(`colcon build` + `source install/setup.bash`) it launches the odometry config renamed and
namespaced, as a user would with `ros2 launch gpinet_ros register.launch.py config:=odometry
namespace:=car1 node_name:=lidar_odom`, and checks names, params, transport and a clean Ctrl-C.
"""

import os
import signal
import subprocess
import sys

import pytest

pytest.importorskip('rclpy')
pytest.importorskip('launch_ros')

from ros_helpers import (clean_env, diagnostics_values, Probe, REPO,  # noqa: E402
                         START_TIMEOUT)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN = '''
import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
ld = LaunchDescription([IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]),
    launch_arguments=[a.split(':=', 1) for a in sys.argv[2:]])])
service = LaunchService()
service.include_launch_description(ld)
sys.exit(service.run())
'''


def test_launch_file_starts_a_renamed_namespaced_node(ros_context, tmp_path):
    from ament_index_python.packages import (get_package_share_directory,
                                             PackageNotFoundError)
    from diagnostic_msgs.msg import DiagnosticArray

    try:
        get_package_share_directory('gpinet_ros')
    except PackageNotFoundError:
        pytest.skip('gpinet_ros is not on the ament index (colcon build, source setup.bash)')
    log = tmp_path / 'launch.log'
    with open(log, 'w') as out:
        proc = subprocess.Popen(
            [sys.executable, '-c', RUN, str(REPO / 'launch' / 'register.launch.py'),
             'config:=odometry', 'namespace:=car1', 'node_name:=lidar_odom'],
            cwd=tmp_path, env=clean_env(), stdout=out, stderr=subprocess.STDOUT,
            start_new_session=True)
        probe = Probe('launch_probe')
        diags = probe.collect(DiagnosticArray, '/diagnostics')
        try:
            values = probe.spin_until(lambda: proc.poll() is None and next((
                v for v in (diagnostics_values(m, 'car1/lidar_odom') for m in diags) if v),
                None), START_TIMEOUT, 'the launched node')
            assert values['mode'] == 'odometry'                 # the /** params file applied
            assert ('lidar_odom', '/car1') in probe.node.get_node_names_and_namespaces()
            assert probe.node.count_subscribers('/car1/points') == 1
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(60)
        finally:
            probe.node.destroy_node()
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text()
    assert 'transport: Fast DDS profiles from $FASTRTPS_DEFAULT_PROFILES_FILE' in text, text
    assert 'fastdds_large_messages.xml' in text and 'Traceback' not in text
    assert 'stopped: received' in text and 'process has finished cleanly' in text, text


def _launch(tmp_path, *args, timeout=120):
    proc = subprocess.run([sys.executable, '-c', RUN, str(REPO / 'launch' / 'register.launch.py'),
                           *args], cwd=tmp_path, env=clean_env(), capture_output=True, text=True,
                          timeout=timeout)
    return proc.returncode, proc.stdout + proc.stderr


def test_launch_refuses_an_unknown_config_in_one_line(tmp_path):
    """Issue 27 item 1: `config:=odometri` used to start the node in pair mode, indoor."""
    code, text = _launch(tmp_path, 'config:=odometri')
    errors = [x for x in text.splitlines() if 'ERROR' in x or 'odometri' in x]
    assert code != 0 and len(errors) == 1, text
    assert 'config:=odometri is unknown' in errors[0] and 'odometry' in errors[0], text
    assert 'register_node' not in text and 'process started' not in text, text


SHOW = '''
import sys
from launch.launch_description_sources import get_launch_description_from_python_launch_file
from launch.substitutions import TextSubstitution
for arg in get_launch_description_from_python_launch_file(sys.argv[1]).get_launch_arguments():
    plain = all(isinstance(s, TextSubstitution) for s in arg.default_value)
    print(arg.name, plain, repr(arg.description))
'''


def test_show_args_defaults_are_plain_and_described(tmp_path):
    """Issue 27 item 5: what `--show-args` lists, from the launch description itself."""
    from gpinet_ros.ros.launch_args import ARGUMENTS

    launch_file = str(REPO / 'launch' / 'register.launch.py')
    proc = subprocess.run([sys.executable, '-c', SHOW, launch_file], cwd=tmp_path,
                          env=clean_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = [x.split(' ', 2) for x in proc.stdout.splitlines()]
    assert [r[0] for r in rows] == [a.name for a in ARGUMENTS], proc.stdout
    for name, plain, description in rows:
        assert plain == 'True' and description != repr('no description given'), name
