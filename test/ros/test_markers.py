"""Correspondence markers: namespaces, colours, caps, the estimate applied to the source side."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from gpinet_ros.ros.conversions import ns_to_stamp  # noqa: E402
from gpinet_ros.ros.markers import correspondence_markers, rejected_markers  # noqa: E402

pytestmark = pytest.mark.ros


def test_markers():
    from visualization_msgs.msg import Marker

    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, 3] = (1.0, 0.0, 0.0)
    src = rng.normal(size=(300, 3))
    tgt = src + T[:3, 3]
    tgt[200:] += 5.0                                   # the last 100 are outliers
    mask = np.arange(300) < 200
    out = correspondence_markers(np.hstack([src, tgt]), mask, T, 'map', ns_to_stamp(7), 50)
    assert out.markers[0].action == Marker.DELETEALL
    inl, outl = out.markers[1:]
    assert (inl.ns, outl.ns) == ('inliers', 'outliers')
    assert inl.type == Marker.LINE_LIST and len(inl.points) == 100 and len(outl.points) == 100
    assert inl.color.g > 0.5 and outl.color.r > 0.5 and inl.header.frame_id == 'map'
    ends = np.array([[p.x, p.y, p.z] for p in inl.points]).reshape(-1, 2, 3)
    assert np.allclose(ends[:, 0], ends[:, 1])         # source side drawn after T
    only_inliers = correspondence_markers(np.hstack([src, tgt]), np.ones(300, bool), T, 'map',
                                          ns_to_stamp(7), 1000)
    assert [m.ns for m in only_inliers.markers[1:]] == ['inliers']
    with pytest.raises(ValueError):
        correspondence_markers(np.zeros((3, 6)), np.zeros(2, bool), T, 'map', ns_to_stamp(0))


def test_rejected_markers_namespace_reason_and_cap():
    from visualization_msgs.msg import Marker

    rng = np.random.default_rng(1)
    T = np.eye(4)
    T[:3, 3] = (0.0, 2.0, 0.0)
    src = rng.normal(size=(120, 3))
    corr = np.hstack([src, src + 7.0])
    out = rejected_markers(corr, T, 'confidence 0.05 < acceptance.min_confidence 0.5', 'map',
                           ns_to_stamp(3), max_lines=30)
    assert out.markers[0].action == Marker.DELETEALL
    lines, text = out.markers[1:]
    assert {lines.ns, text.ns} == {'rejected'} and (lines.id, text.id) == (0, 1)
    assert lines.type == Marker.LINE_LIST and len(lines.points) == 60
    ends = np.array([[p.x, p.y, p.z] for p in lines.points]).reshape(-1, 2, 3)
    np.testing.assert_allclose(ends[:, 0] - T[:3, 3], src[np.isin(
        np.arange(120), np.linspace(0, 119, 30).round().astype(int))])   # source under T
    assert text.type == Marker.TEXT_VIEW_FACING and text.header.frame_id == 'map'
    assert text.text == 'rejected: confidence 0.05 < acceptance.min_confidence 0.5'
    # no correspondences, or a pose that is not finite: the reason alone
    for c, M in ((np.zeros((0, 6)), T), (corr, np.full((4, 4), np.nan))):
        only = rejected_markers(c, M, 'transform is not finite', 'map', ns_to_stamp(3))
        assert [m.type for m in only.markers[1:]] == [Marker.TEXT_VIEW_FACING]


def test_launch_file_compiles_and_builds_where_launch_ros_exists():
    import py_compile

    from ros_helpers import REPO

    path = REPO / 'launch' / 'register.launch.py'
    py_compile.compile(str(path), doraise=True)
    pytest.importorskip('launch_ros')
    import importlib.util

    spec = importlib.util.spec_from_file_location('register_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.generate_launch_description().entities
