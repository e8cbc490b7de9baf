"""register_node in pair mode, in its own process: pose, markers, overload, parameters, bad input.

The node is started once per module (torch + Open3D import takes seconds) with SIGINT to its
process group at the end, which must give exit code 0.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import (diagnostics_values, record_row, RESULT_TIMEOUT,  # noqa: E402
                         serve_pair_node)

from gpinet_ros.core.profiles import success_thresholds  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

INDOOR = success_thresholds('indoor')   # degrees, metres: the 3DMatch success thresholds
MAX_LINES = 40


@pytest.fixture(scope='module')
def pair_node(ros_context, tmp_path_factory):
    yield from serve_pair_node('pair_probe', {'publish_aligned': True,
                                              'markers.max_lines': MAX_LINES},
                               tmp_path_factory.mktemp('pair') / 'node.log')


@pytest.fixture(scope='module')
def clouds(threedmatch_pair):
    from gpinet_ros.ros.conversions import xyz_to_cloud

    src, tgt, T = threedmatch_pair
    return xyz_to_cloud(src, 'cam_src'), xyz_to_cloud(tgt, 'cam_tgt'), T


_stamp_counter = [1000]


def _send_pair(probe, src, tgt, dt_ns=0):
    from gpinet_ros.ros.conversions import ns_to_stamp

    _stamp_counter[0] += 1
    stamp = _stamp_counter[0] * 1_000_000_000
    src.header.stamp, tgt.header.stamp = ns_to_stamp(stamp), ns_to_stamp(stamp + dt_ns)
    probe.tgt.publish(tgt)
    probe.src.publish(src)
    return stamp


def _transform_at(probe, stamp):
    from gpinet_ros.ros.conversions import stamp_to_ns

    return next((m for m in probe.transforms if stamp_to_ns(m.header.stamp) == stamp), None)


def _diag_after(probe, start, pred):
    for msg in probe.diags[start:]:
        values = diagnostics_values(msg)
        if values and pred(values):
            return values
    return None


def test_pair_returns_reference_pose_with_markers(pair_node, clouds):
    from gpinet_ros.core.geometry import pose_errors
    from gpinet_ros.ros.conversions import cloud_to_xyz, transform_to_matrix
    from visualization_msgs.msg import Marker

    src, tgt, T_gt = clouds
    stamp = _send_pair(pair_node, src, tgt, dt_ns=10_000_000)     # within sync.slop
    msg = pair_node.spin_until(lambda: _transform_at(pair_node, stamp), RESULT_TIMEOUT,
                               'transform')
    assert (msg.header.frame_id, msg.child_frame_id) == ('cam_tgt', 'cam_src')
    re, te = pose_errors(transform_to_matrix(msg), T_gt)
    assert re < INDOOR[0] and te < INDOOR[1], (re, te)
    # markers: DELETEALL, then capped LINE_LISTs in the target frame, stamped like the source
    markers = pair_node.spin_until(lambda: pair_node.markers, 10.0, 'markers')[-1].markers
    assert markers[0].action == Marker.DELETEALL
    by_ns = {m.ns: m for m in markers[1:]}
    assert 'inliers' in by_ns and set(by_ns) <= {'inliers', 'outliers'}
    for m in by_ns.values():
        assert m.type == Marker.LINE_LIST and m.header.frame_id == 'cam_tgt'
        assert m.header.stamp == src.header.stamp
        assert len(m.points) % 2 == 0 and 0 < len(m.points) <= 2 * MAX_LINES
        assert m.scale.x > 0 and m.color.a > 0 and m.pose.orientation.w == 1.0
    assert by_ns['inliers'].color.g > 0.5 and by_ns['inliers'].color.r < 0.5
    if 'outliers' in by_ns:
        assert by_ns['outliers'].color.r > 0.5
    # inlier lines are short once the estimate is applied
    ends = np.array([[p.x, p.y, p.z] for p in by_ns['inliers'].points]).reshape(-1, 2, 3)
    assert np.median(np.linalg.norm(ends[:, 0] - ends[:, 1], axis=1)) < 0.1
    aligned = pair_node.spin_until(lambda: pair_node.aligned, 10.0, 'aligned_points')[-1]
    assert aligned.header.frame_id == 'cam_tgt'
    assert cloud_to_xyz(aligned).shape[0] == cloud_to_xyz(src).shape[0]
    values = pair_node.spin_until(lambda: _diag_after(
        pair_node, 0, lambda v: v['level'] == b'\x00' and 'inlier_ratio' in v), 10.0,
        'confidence on /diagnostics')
    assert float(values['inlier_ratio']) > 0 and 'time_estimate_ms' in values
    assert float(values['latency_ms']) > 0 and int(values['num_inliers']) >= 12
    assert float(values['confidence']) >= 0.5 and 'verify_overlap_src' in values


def test_callbacks_keep_running_while_registering(pair_node, clouds):
    """A burst of pairs while the worker is busy: newest pair wins, the rest are dropped."""
    src, tgt, _ = clouds
    start = len(pair_node.diags)
    stamps = []
    for _ in range(6):
        stamps.append(_send_pair(pair_node, src, tgt))
        pair_node.spin_for(0.05)
    last = pair_node.spin_until(lambda: _transform_at(pair_node, stamps[-1]), RESULT_TIMEOUT,
                                'the newest pair')
    assert last is not None
    pair_node.spin_until(lambda: _diag_after(
        pair_node, start, lambda v: int(v['dropped']) >= 1), 10.0, 'dropped count')
    # not every pair was registered, but every cloud was received
    pair_node.spin_until(lambda: int(diagnostics_values(pair_node.diags[-1]).get(
        'received', 0)) >= 12, 10.0, 'received count')
    done = [s for s in stamps if _transform_at(pair_node, s)]
    assert len(done) < len(stamps)


def test_parameter_update_takes_effect_and_bad_values_are_rejected(pair_node, clouds):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = pair_node.node.create_client(SetParameters, '/gpinet_register/set_parameters')

    def set_params(**values):
        req = SetParameters.Request(parameters=[Parameter(k.replace('__', '.'), value=v)
                                                .to_parameter_msg() for k, v in values.items()])
        return pair_node.call(client, req).results

    # rejected, each with a reason: out of range, cross-field rule, read-only, wrong type
    for label, bad in (('out of range', {'nsm__inlier_threshold': -1.0}),
                       ('cross-field rule (k2 > k1)', {'nsm__k2': 999}),
                       ('read-only', {'mode': 'odometry'}),
                       ('wrong type: string for a double', {'nsm__inlier_threshold': 'wide'})):
        (res,) = set_params(**bad)
        assert not res.successful and res.reason, bad
        (name, value), = bad.items()
        record_row('parameters', f'runtime update, {label}: {name.replace("__", ".")}={value!r}',
                   'rejected with a reason, old value kept', f'rejected: {res.reason}')
    # accepted and in effect: an impossible inlier count makes the next pair fail (no output)
    (res,) = set_params(acceptance__min_inliers=100000)
    assert res.successful, res.reason
    src, tgt, _ = clouds
    start = len(pair_node.diags)
    stamp = _send_pair(pair_node, src, tgt)
    values = pair_node.spin_until(lambda: _diag_after(
        pair_node, start, lambda v: 'nothing published' in v['message']), RESULT_TIMEOUT,
        'failure on /diagnostics')
    assert values['level'] != b'\x00'
    pair_node.spin_for(0.5)
    assert _transform_at(pair_node, stamp) is None
    (res,) = set_params(acceptance__min_inliers=12)
    assert res.successful
    stamp = _send_pair(pair_node, src, tgt)
    pair_node.spin_until(lambda: _transform_at(pair_node, stamp), RESULT_TIMEOUT,
                         'transform after restoring the threshold')


@pytest.mark.parametrize('case', ['empty', 'missing_z', 'all_nan'])
def test_bad_input_is_reported_and_node_keeps_serving(pair_node, clouds, case):
    from gpinet_ros.ros.conversions import xyz_to_cloud

    src, tgt, _ = clouds
    if case == 'empty':
        bad = xyz_to_cloud(np.zeros((0, 3)), 'cam_src')
    elif case == 'all_nan':
        bad = xyz_to_cloud(np.full((500, 3), np.nan), 'cam_src')
    else:
        bad = xyz_to_cloud(np.random.default_rng(0).normal(size=(500, 3)), 'cam_src')
        bad.fields = bad.fields[:2]
    start = len(pair_node.diags)
    stamp = _send_pair(pair_node, bad, tgt)
    values = pair_node.spin_until(lambda: _diag_after(      # the status of this very cloud
        pair_node, start, lambda v: 'skipped' in v['message']
        and v.get('stamp_ns') == str(stamp)), RESULT_TIMEOUT, 'a warning')
    assert {'empty': 'only 0 finite', 'all_nan': 'only 0 finite',
            'missing_z': "no 'z' field"}[case] in values['message']
    assert 'source cloud' in values['message']
    assert _transform_at(pair_node, stamp) is None
    assert pair_node.proc.poll() is None
    label = {'empty': 'empty cloud (0 points)', 'missing_z': "missing 'z' field",
             'all_nan': 'all points NaN'}[case]
    record_row('clouds', label, 'warning, nothing published',
               values['message'].replace('pair input skipped: ', 'skipped: '))


def test_aligned_points_advertised_only_while_enabled(pair_node):
    """Item 10 of issue 12: no aligned_points publisher while publish_aligned is false."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = pair_node.node.create_client(SetParameters, '/gpinet_register/set_parameters')

    def set_aligned(value):
        req = SetParameters.Request(parameters=[
            Parameter('publish_aligned', value=value).to_parameter_msg()])
        assert pair_node.call(client, req).results[0].successful

    count = pair_node.node.count_publishers
    assert count('aligned_points') == 1                   # started with publish_aligned true
    set_aligned(False)
    pair_node.spin_until(lambda: count('aligned_points') == 0, 10.0, 'aligned_points gone')
    set_aligned(True)
    pair_node.spin_until(lambda: count('aligned_points') == 1, 10.0, 'aligned_points back')


def test_rejected_result_publishes_no_transform_and_markers_in_rejected_namespace(
        pair_node, clouds):
    """Issue 10: a rejected result publishes nothing on `transform`; its markers (reason and
    correspondences under the rejected pose) go to namespace 'rejected' only, and the next
    accepted result draws inliers/outliers again with no 'rejected' marker left."""
    from gpinet_ros.ros.conversions import stamp_to_ns, xyz_to_cloud
    from shapes import DEGENERATE
    from visualization_msgs.msg import Marker

    def markers_at(stamp):
        return next((a for a in reversed(pair_node.markers) if a.markers[1:]
                     and stamp_to_ns(a.markers[-1].header.stamp) == stamp), None)

    plane = DEGENERATE['plane'](np.random.default_rng(7), n=8000, half=2.0)
    start = len(pair_node.diags)
    stamp = _send_pair(pair_node, xyz_to_cloud(plane + [0.3, 0.1, 0.0], 'cam_src'),
                       xyz_to_cloud(plane, 'cam_tgt'))
    values = pair_node.spin_until(lambda: _diag_after(
        pair_node, start, lambda v: 'nothing published' in v['message']
        and v.get('stamp_ns') == str(stamp)), RESULT_TIMEOUT, 'the rejection')
    assert 'degenerate geometry' in values['message']
    arr = pair_node.spin_until(lambda: markers_at(stamp), 10.0, 'rejected markers')
    assert arr.markers[0].action == Marker.DELETEALL
    assert {m.ns for m in arr.markers[1:]} == {'rejected'}
    by_type = {m.type: m for m in arr.markers[1:]}
    text = by_type[Marker.TEXT_VIEW_FACING]
    assert text.text.startswith('rejected: ') and 'degenerate geometry' in text.text
    for m in arr.markers[1:]:
        assert m.header.frame_id == 'cam_tgt' and m.header.stamp.sec == stamp // 10 ** 9
        assert m.color.a > 0 and m.pose.orientation.w == 1.0
    if Marker.LINE_LIST in by_type:
        lines = by_type[Marker.LINE_LIST]
        assert 0 < len(lines.points) <= 2 * MAX_LINES and len(lines.points) % 2 == 0
    pair_node.spin_for(0.5)
    assert _transform_at(pair_node, stamp) is None
    # an accepted pair afterwards: transform, and markers without the 'rejected' namespace
    src, tgt, _ = clouds
    good = _send_pair(pair_node, src, tgt)
    pair_node.spin_until(lambda: _transform_at(pair_node, good), RESULT_TIMEOUT, 'transform')
    arr = pair_node.spin_until(lambda: markers_at(good), 10.0, 'markers of the good pair')
    assert arr.markers[0].action == Marker.DELETEALL
    assert 'inliers' in {m.ns for m in arr.markers[1:]}
    assert 'rejected' not in {m.ns for m in arr.markers[1:]}
