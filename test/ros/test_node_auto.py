"""register_node on config/auto.yaml (profile auto): the first pair resolves the scale, the node
logs it, puts it on /diagnostics and sets the scale parameters to the values in use."""

import pytest

pytest.importorskip('rclpy')

from ros_helpers import diagnostics_values, RESULT_TIMEOUT, serve_pair_node  # noqa: E402

from gpinet_ros.core.profiles import success_thresholds  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope='module')
def auto_node(ros_context, tmp_path_factory):
    yield from serve_pair_node('auto_probe', {}, tmp_path_factory.mktemp('auto') / 'node.log',
                               params='auto.yaml')


def test_first_pair_resolves_and_reports_the_scale(auto_node, threedmatch_pair):
    from rcl_interfaces.srv import GetParameters

    from gpinet_ros.core.geometry import pose_errors
    from gpinet_ros.ros.conversions import ns_to_stamp, transform_to_matrix, xyz_to_cloud

    def values():
        for msg in reversed(auto_node.diags):
            v = diagnostics_values(msg)
            if v:
                return v
        return {}

    auto_node.spin_until(lambda: 'scale' in values(), 10.0, 'diagnostics before input')
    assert values()['scale'].startswith('auto, resolved on the first input')
    src, tgt, T_gt = threedmatch_pair
    src_msg, tgt_msg = xyz_to_cloud(src, 'cam'), xyz_to_cloud(tgt, 'cam')
    src_msg.header.stamp = tgt_msg.header.stamp = ns_to_stamp(5_000_000_000)
    auto_node.tgt.publish(tgt_msg)
    auto_node.src.publish(src_msg)
    msg = auto_node.spin_until(lambda: auto_node.transforms, RESULT_TIMEOUT, 'transform')[-1]
    re, te = pose_errors(transform_to_matrix(msg), T_gt)
    max_re, max_te = success_thresholds('indoor')
    assert re < max_re and te < max_te, (re, te)
    v = auto_node.spin_until(lambda: values() if 'preset' in values() else None, 10.0,
                             'scale on /diagnostics')
    assert v['preset'] == 'indoor' and 'preset indoor' in v['scale']
    scale = float(v['scale_m'])
    assert 0.02 < scale < 0.1                       # a 3DMatch fragment: about 0.044 m
    client = auto_node.node.create_client(GetParameters, '/gpinet_register/get_parameters')
    got = auto_node.call(client, GetParameters.Request(
        names=['profile', 'preprocess.voxel_size', 'features.fpfh_radius'])).values
    assert got[0].string_value == 'auto'            # what was asked for, read-only
    assert got[1].double_value == pytest.approx(scale, abs=1e-6)
    assert got[2].double_value == pytest.approx(5 * scale, abs=1e-5)
    assert 'scale: auto' in auto_node.log.read_text()
