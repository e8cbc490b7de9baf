"""Generated parameters: YAML <-> dataclasses 1:1, descriptors, casts and rejections (no spin)."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import REPO  # noqa: E402
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from gpinet_ros.core.config import flatten, profile_config, read_params_file  # noqa: E402
from gpinet_ros.ros.node_config import NodeConfig  # noqa: E402
from gpinet_ros.ros.params import (apply_updates, declare_config, given_core_params,  # noqa: E402,E501
                                   specs)

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('name, mode, profile', [('indoor', 'pair', 'indoor'),
                                                 ('outdoor', 'pair', 'outdoor'),
                                                 ('odometry', 'odometry', 'outdoor'),
                                                 ('auto', 'pair', 'auto'),
                                                 ('odometry_auto', 'odometry', 'auto')])
def test_yaml_mirrors_dataclasses(name, mode, profile):
    flat = read_params_file(REPO / 'config' / f'{name}.yaml')
    core = flatten(profile_config(profile)) if profile != 'auto' else {'profile': 'auto'}
    expected = {**flatten(NodeConfig(mode=mode)), **core}   # auto: no core field given
    assert flat == expected, 'regenerate: python -m gpinet_ros.ros.config_files'
    for key, value in flat.items():      # types too: 1.0 for doubles, never a bare 1
        assert type(value) is type(expected[key]), key


def _node(ros_context, overrides=None, args=None):
    from rclpy.context import Context
    from rclpy.node import Node

    if args is None:
        return Node('gpinet_register', parameter_overrides=[
            Parameter(k, value=v) for k, v in (overrides or {}).items()])
    ctx = Context()
    ros_context.init(args=['x', '--ros-args'] + args, context=ctx)
    return Node('gpinet_register', context=ctx)


def test_defaults_and_profile(ros_context):
    node = _node(ros_context)
    assert declare_config(node) == (profile_config('auto'), NodeConfig())
    assert given_core_params(node) == set()
    d = node.describe_parameter('nsm.inlier_threshold')
    assert d.floating_point_range and d.floating_point_range[0].from_value > 0 and d.description
    assert node.describe_parameter('mode').read_only
    assert node.describe_parameter('estimator.weights').read_only
    assert not node.describe_parameter('sync.slop').read_only
    node.destroy_node()
    node = _node(ros_context, {'profile': 'outdoor', 'mode': 'odometry'})
    core, cfg = declare_config(node)
    assert core == profile_config('outdoor') and cfg.mode == 'odometry'
    node.destroy_node()


def test_auto_params_file_gives_only_what_it_names(ros_context):
    node = _node(ros_context, args=['--params-file', str(REPO / 'config' / 'auto.yaml'),
                                    '-p', 'features.fpfh_radius:=1.5'])
    core, cfg = declare_config(node)
    assert core.profile == 'auto' and core.features.fpfh_radius == 1.5
    assert given_core_params(node) == {'features.fpfh_radius'}     # wins over auto's
    node.destroy_node()


def test_params_file_through_rcl(ros_context):
    node = _node(ros_context, args=['--params-file', str(REPO / 'config' / 'odometry.yaml'),
                                    '-p', 'nsm.k1:=40'])
    core, cfg = declare_config(node)
    assert cfg.mode == 'odometry' and core.profile == 'outdoor' and core.nsm.k1 == 40
    ctx = node.context
    node.destroy_node()
    ctx.try_shutdown()


def test_cli_value_of_the_wrong_type_is_refused_not_ignored(ros_context):
    """With a `/**` file, rcl keeps the file's 30 over `-p nsm.k1:=abc` without a word."""
    from gpinet_ros.ros.params import cli_overrides

    args = ['--params-file', str(REPO / 'config' / 'odometry.yaml'), '-p', 'nsm.k1:=abc',
            '-p', 'sync.slop:=1', '-p', 'other_node:nsm.k1:=x']
    assert cli_overrides(['n', '--ros-args'] + args) == {'nsm.k1': 'abc', 'sync.slop': 1}
    node = _node(ros_context, args=args)
    assert node._parameter_overrides['nsm.k1'].value == 30          # the quirk itself
    with pytest.raises(ValueError, match="nsm.k1:=abc: nsm.k1: expected int, got str"):
        declare_config(node, cli=cli_overrides(['n', '--ros-args'] + args))
    ctx = node.context
    node.destroy_node()
    ctx.try_shutdown()


def test_int_for_double_is_cast(ros_context):
    node = _node(ros_context, {'nsm.inlier_threshold': 1, 'sync.slop': 0})
    core, cfg = declare_config(node)
    assert core.nsm.inlier_threshold == 1.0 and isinstance(core.nsm.inlier_threshold, float)
    assert cfg.sync.slop == 0.0
    node.destroy_node()


@pytest.mark.parametrize('overrides, error', [
    ({'nsm.inlier_threshold': -1.0}, InvalidParameterValueException),   # out of range
    ({'profile': 'underwater'}, ValueError),                             # unknown profile
    ({'nsm.k2': 50}, ValueError),                                        # k2 > k1 rule
    ({'mode': 'bogus'}, ValueError),
])
def test_bad_startup_values_raise(ros_context, overrides, error):
    node = _node(ros_context, overrides)
    with pytest.raises(error):
        declare_config(node)
    node.destroy_node()


def test_apply_updates():
    core, cfg = profile_config('indoor'), NodeConfig()
    new_core, new_cfg = apply_updates(core, cfg, [Parameter('nsm.inlier_threshold', value=0.2),
                                                  Parameter('markers.max_lines', value=5)])
    assert new_core.nsm.inlier_threshold == 0.2 and new_cfg.markers.max_lines == 5
    assert apply_updates(core, cfg, [Parameter('sync.slop', value=0.1)])[0] is core
    with pytest.raises(ValueError, match='nsm.k2'):
        apply_updates(core, cfg, [Parameter('nsm.k2', value=999)])
    with pytest.raises(ValueError, match='expected float'):
        apply_updates(core, cfg, [Parameter('nsm.sigma_d', value='wide')])


def test_every_leaf_is_a_spec():
    names = [s.name for s in specs(NodeConfig())]
    assert names == list(flatten(NodeConfig()))
    core_specs = specs(profile_config('outdoor'))
    assert [s.name for s in core_specs] == list(flatten(profile_config('outdoor')))
    values = {**flatten(NodeConfig()), **flatten(profile_config('outdoor'))}
    for spec in specs(NodeConfig()) + core_specs:
        assert spec.default == values[spec.name], spec.name
        assert type(spec.default) in (bool, int, float, str), spec.name
        assert spec.description.strip(), f'{spec.name} has no description'
        if spec.value_range is not None:
            lo, hi = spec.value_range
            assert lo <= spec.default <= hi, spec.name
    read_only = {s.name for s in core_specs if s.read_only}
    assert {'profile', 'estimator.method'} <= read_only and 'nsm.k1' not in read_only


def test_fastdds_profile_gives_a_large_shared_memory_segment():
    import xml.etree.ElementTree as ET

    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(REPO / 'config' / 'fastdds_large_messages.xml').getroot()
    shm = [t for t in root.iterfind('.//f:transport_descriptor', ns)
           if t.findtext('f:type', namespaces=ns) == 'SHM']
    assert shm and int(shm[0].findtext('f:segment_size', namespaces=ns)) >= 8 * 2 ** 20
    user = root.findtext('.//f:participant/f:rtps/f:userTransports/f:transport_id',
                         namespaces=ns)
    assert user == shm[0].findtext('f:transport_id', namespaces=ns)
    assert root.find('.//f:participant', ns).get('is_default_profile') == 'true'


def test_descriptors_carry_choices_and_read_only_from_the_field_metadata():
    from gpinet_ros.core.config import GPINetConfig

    by_name = {s.name: s for s in specs(GPINetConfig())}
    icp = by_name['refine.icp'].descriptor()
    assert icp.additional_constraints == 'one of: none, gicp, vgicp, plane_icp, icp'
    assert 'vgicp' in icp.description and not icp.read_only
    assert all(s.read_only for n, s in by_name.items() if n.startswith('estimator.'))
    assert by_name['profile'].read_only and not by_name['nsm.k1'].read_only
    node_specs = {s.name: s for s in specs(NodeConfig())}
    assert node_specs['mode'].read_only and 'odometry' in node_specs['mode'].description
    assert node_specs['qos.reliable'].read_only and not node_specs['sync.slop'].read_only


def test_int_to_double_casts_only_doubles():
    from gpinet_ros.ros.params import int_to_double

    cast = int_to_double(specs(NodeConfig()))
    out = cast([Parameter('sync.slop', value=1), Parameter('markers.max_lines', value=3),
                Parameter('sync.slop', value='x')])
    assert out[0].type_ == Parameter.Type.DOUBLE and out[0].value == 1.0
    assert out[1].type_ == Parameter.Type.INTEGER and out[2].type_ == Parameter.Type.STRING


def test_params_file_node_keys_follow_rcl_wildcards(tmp_path):
    from gpinet_ros.ros.params import node_key_matches, params_files, unmatched_params_files

    # what rcl applied (checked against rclpy's parameter overrides on Jazzy)
    table = {'/**': (1, 1, 1), 'gpinet_register': (1, 0, 0), 'car1/gpinet_register': (0, 1, 0),
             '/*/gpinet_register': (0, 1, 0), '/car1/*': (0, 1, 1), '/**/gpinet_register':
             (1, 1, 0), '/*': (1, 0, 0), 'lidar_odom': (0, 0, 0)}
    fqns = ('/gpinet_register', '/car1/gpinet_register', '/car1/lidar_odom')
    for key, expected in table.items():
        assert tuple(int(node_key_matches(key, f)) for f in fqns) == expected, key
    old = tmp_path / 'old.yaml'
    old.write_text('gpinet_register:\n  ros__parameters:\n    mode: odometry\n')
    shipped = REPO / 'config' / 'odometry.yaml'
    argv = ['node', '--ros-args', '--params-file', str(old), '-p', 'a:=1', '--params-file',
            str(shipped), '--', '--params-file', 'not-ros']
    assert params_files(argv) == [str(old), str(shipped)]
    assert unmatched_params_files(params_files(argv), '/car1/lidar_odom') == [
        (str(old), ['gpinet_register'])]
    assert unmatched_params_files([str(old)], '/gpinet_register') == []


def test_transport_profile_applied_only_when_unset():
    from gpinet_ros.ros.transport import apply_transport_profile

    env = {}
    assert 'large-message profile' in apply_transport_profile(env)
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'].endswith('config/fastdds_large_messages.xml')
    own = {'FASTDDS_DEFAULT_PROFILES_FILE': '/my.xml'}
    assert '/my.xml' in apply_transport_profile(own) and len(own) == 1
    out = {'FASTRTPS_DEFAULT_PROFILES_FILE': ''}
    assert 'defaults' in apply_transport_profile(out)
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in out      # Fast DDS would complain about ''
    assert 'defaults' in apply_transport_profile(dict(out))  # ... and children opt out too
    cyclone = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert 'Fast DDS only' in apply_transport_profile(cyclone) and len(cyclone) == 1


def test_sensor_to_base_forms():
    from gpinet_ros.core.geometry import axis_angle_matrix
    from gpinet_ros.ros.node_config import pose_matrix

    assert pose_matrix('') is None
    T = pose_matrix('1 2 3 0 0 0.5')
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(T[:3, :3], axis_angle_matrix(np.array([0, 0, 1.0]), 0.5),
                               atol=1e-12)
    q = pose_matrix('0 0 0 0 0 0.24740396 0.96891242')      # the same yaw as a quaternion
    np.testing.assert_allclose(q[:3, :3], T[:3, :3], atol=1e-7)
    rpy = pose_matrix('0 0 0 0.1 0.2 0.3')[:3, :3]          # fixed axes: Rz(y) Ry(p) Rx(r)
    axes = [axis_angle_matrix(np.eye(3)[i], a) for i, a in enumerate((0.1, 0.2, 0.3))]
    np.testing.assert_allclose(rpy, axes[2] @ axes[1] @ axes[0], atol=1e-12)
    for bad in ('1 2 3', '1 2 3 a b c', '0 0 0 0 0 0 0', '1 2 3 4 5 nan'):
        with pytest.raises(ValueError, match='sensor_to_base'):
            NodeConfig(sensor_to_base=bad).validate()


def test_base_from_sensor_sources():
    from gpinet_ros.ros.frames import BaseFromSensor
    from gpinet_ros.ros.node_config import pose_matrix

    base = BaseFromSensor(node=None)
    assert np.allclose(base.get('', 'velodyne', '1 2 3 0 0 0')[0], np.eye(4))   # no base frame
    T, note = base.get('base_link', 'velodyne', '1 2 3 0 0 0.5')
    assert np.allclose(T, pose_matrix('1 2 3 0 0 0.5')) and note == ''
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        try:
            import tf2_msgs  # noqa: F401
        except ImportError:
            T, note = base.get('base_link', 'velodyne', '')
            assert np.allclose(T, np.eye(4)) and base.assumed
            assert 'neither tf2_ros nor tf2_msgs is installed' in note
            assert base.get('base_link', 'velodyne', '') == (T, '')          # said once


def _tf(parent, child, pose):
    from geometry_msgs.msg import TransformStamped

    from gpinet_ros.ros.conversions import matrix_to_transform
    from gpinet_ros.ros.node_config import pose_matrix

    msg = matrix_to_transform(pose_matrix(pose), TransformStamped().header.stamp, parent, child)
    assert isinstance(msg, TransformStamped)
    return msg


def test_static_transforms_chain_the_tree():
    """/tf_static read without tf2_ros: lookups through common ancestors, both directions."""
    from gpinet_ros.core.geometry import invert
    from gpinet_ros.ros.frames import StaticTransforms
    from gpinet_ros.ros.node_config import pose_matrix

    poses = {'lidar': '1.2 0 1.7 0 0.05 0.3', 'imu': '0.1 0.2 0.3 0.1 0 0',
             'cam': '0.5 0 1 0 0 1.5'}
    tree = StaticTransforms()
    tree.add([_tf('base_link', 'lidar', poses['lidar']), _tf('lidar', 'imu', poses['imu'])])
    tree.add([_tf('/base_link', 'cam', poses['cam'])])      # a leading slash is the same frame
    T = {k: pose_matrix(v) for k, v in poses.items()}
    np.testing.assert_allclose(tree.lookup('base_link', 'lidar'), T['lidar'], atol=1e-9)
    np.testing.assert_allclose(tree.lookup('base_link', 'imu'), T['lidar'] @ T['imu'],
                               atol=1e-9)
    np.testing.assert_allclose(tree.lookup('imu', 'base_link'), invert(T['lidar'] @ T['imu']),
                               atol=1e-9)
    np.testing.assert_allclose(tree.lookup('cam', 'imu'),
                               invert(T['cam']) @ T['lidar'] @ T['imu'], atol=1e-9)
    np.testing.assert_allclose(tree.lookup('lidar', 'lidar'), np.eye(4))
    assert tree.lookup('base_link', 'radar') is None and tree.lookup('map', 'lidar') is None
    tree.add([_tf('base_link', 'lidar', '0 0 2 0 0 0')])        # re-latched: replaces
    np.testing.assert_allclose(tree.lookup('base_link', 'lidar'), pose_matrix('0 0 2 0 0 0'))
    tree.add([_tf('imu', 'base_link', '0 0 0 0 0 0')])          # a cycle ends the walk
    assert tree.lookup('map', 'imu') is None
