"""Issue 27 items 1 and 5, and config/gpinet.rviz, without launch_ros (not on PyPI).

launch/register.launch.py declares gpinet_ros/ros/launch_args.py's ARGUMENTS and resolves them
with its ``resolve``; ``python -m gpinet_ros.ros.launch_args`` runs that resolution as its own
process, as `ros2 launch` would. test_launch.py launches the real file where launch_ros exists.
"""

import os
import subprocess
import sys

import pytest
import yaml

from ros_helpers import clean_env, REPO

from gpinet_ros.ros.launch_args import ARGUMENTS, CONFIGS, resolve
from gpinet_ros.ros.node_config import NodeConfig, TOPIC_TYPES

pytestmark = pytest.mark.ros
CONFIG_DIR = REPO / 'config'


def _run(*cmd):
    proc = subprocess.run(list(cmd), env=clean_env(), cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


def _launch_args(*args):
    return _run(sys.executable, '-m', 'gpinet_ros.ros.launch_args', *args)


@pytest.mark.parametrize('arg, words', [
    ('config:=odometri', ['config:=odometri is unknown', *CONFIGS]),
    ('params_file:=/no/such/my.yaml', ['params_file:=/no/such/my.yaml: no such file'])])
def test_unknown_config_or_missing_params_file_is_one_line_error(arg, words):
    """Item 1: a typo in `config` used to warn, then run in pair mode with the indoor file."""
    code, out, err = _launch_args(arg)
    assert code == 1 and out == '', (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), err


def test_node_refuses_a_missing_params_file_in_one_line():
    """Item 1 for the node itself (rcl says it in two lines, the first a bare 'Failed to
    parse global arguments')."""
    from gpinet_ros.ros.process import installed_executable

    exe = installed_executable()
    if exe is None:
        pytest.skip('no colcon build of register_node (source /work/tools/wtenv.sh)')
    code, out, err = _run(str(exe), '--ros-args', '--params-file', '/no/such/odometri.yaml')
    lines = (out + err).strip().splitlines()
    assert code == 1 and len(lines) == 1, out + err
    assert '/no/such/odometri.yaml' in lines[0] and 'no such readable file' in lines[0]


def test_show_args_has_plain_defaults_and_descriptions():
    """Item 5: `--show-args` showed a raw substitution as params_file's default and no text
    for namespace, node_name, log_level."""
    code, out, err = _launch_args('--show-args')
    assert code == 0, err
    for a in ARGUMENTS:
        block = out.split(f"    '{a.name}':\n", 1)[1].split('\n\n', 1)[0].splitlines()
        assert len(block) == 2 and len(block[0].strip()) > 10, (a.name, block)
        assert block[1].strip() == f"(default: '{a.default}')", (a.name, block)
        assert 'Substitution' not in a.default and '$(' not in a.default
    names = [a.name for a in ARGUMENTS]
    assert len(names) == len(set(names))
    assert set(TOPIC_TYPES) <= set(names)               # every node topic is remappable


def test_resolution_of_the_arguments(tmp_path):
    r = resolve({}, CONFIG_DIR, env={})
    assert r.params_file == str(CONFIG_DIR / 'auto.yaml') and not r.rviz
    assert r.fastdds_profile == str(CONFIG_DIR / 'fastdds_large_messages.xml')
    mine = tmp_path / 'mine.yaml'
    mine.write_text('/**:\n  ros__parameters: {}\n')
    r = resolve({'config': 'odometri', 'params_file': str(mine), 'rviz': 'true',
                 'fixed_frame': 'map', 'fastdds_profile': ''}, CONFIG_DIR,
                env={'FASTRTPS_DEFAULT_PROFILES_FILE': '/x.xml'})
    assert r.params_file == str(mine) and r.fastdds_profile == '' and r.rviz
    assert r.rviz_arguments == ('-d', str(CONFIG_DIR / 'gpinet.rviz'), '-f', 'map')
    env = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(mine)}
    assert resolve({'config': 'odometry'}, CONFIG_DIR, env).fastdds_profile == str(mine)
    for bad in ({'rviz': 'yes'}, {'log_level': 'loud'}, {'fastdds_profile': '/no/x.xml'}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            resolve(bad, CONFIG_DIR, env={})


# RViz display class -> the message type it subscribes to
RVIZ_TYPES = {'rviz_default_plugins/PointCloud2': 'sensor_msgs/msg/PointCloud2',
              'rviz_default_plugins/MarkerArray': 'visualization_msgs/msg/MarkerArray',
              'rviz_default_plugins/Odometry': 'nav_msgs/msg/Odometry'}


def _displays(items):
    for d in items:
        yield d
        yield from _displays(d.get('Displays', []))


def test_rviz_config_shows_the_node_topics():
    """config/gpinet.rviz names only the node's topics, with a display of their type, shows
    every cloud, marker and odometry topic of the node, and TF, in the node's odom frame."""
    rviz = yaml.safe_load((CONFIG_DIR / 'gpinet.rviz').read_text())
    manager = rviz['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == NodeConfig().odom_frame
    shown = {}
    for d in _displays(manager['Displays']):
        topic = d.get('Topic', {}).get('Value')
        if topic is not None:
            assert topic in TOPIC_TYPES, f'{d["Name"]}: {topic} is no topic of the node'
            assert RVIZ_TYPES[d['Class']] == TOPIC_TYPES[topic][0], d['Name']
            shown[topic] = d
    viewable = {t for t, (kind, _) in TOPIC_TYPES.items() if kind in RVIZ_TYPES.values()}
    assert set(shown) == viewable
    assert any(d['Class'] == 'rviz_default_plugins/TF' for d in _displays(manager['Displays']))
    assert shown['odometry']['Keep'] > 1                # a trail: the odometry path
    for t in ('points', 'source_points', 'target_points'):  # matches a driver's either QoS
        assert shown[t]['Topic']['Reliability Policy'] == 'Best Effort', t


def test_rviz_config_is_installed():
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

    try:
        share = get_package_share_directory('gpinet_ros')
    except PackageNotFoundError:
        pytest.skip('gpinet_ros is not on the ament index (colcon build, source setup.bash)')
    installed = os.path.join(share, 'config', 'gpinet.rviz')   # setup.py's data_files
    assert open(installed).read() == (CONFIG_DIR / 'gpinet.rviz').read_text()
