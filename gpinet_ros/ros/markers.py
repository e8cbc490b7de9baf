"""Correspondence lines for RViz: arrays in, visualization_msgs/MarkerArray out.

An accepted result draws namespaces 'inliers' and 'outliers'; a rejected one (nothing on
`transform`) draws namespace 'rejected' only: its correspondences under the rejected pose and
a text with the reason, so a stale accepted display never stands for a rejected pair.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from gpinet_ros.core.correspondences import (evenly_spaced, INLIER_RGBA, OUTLIER_RGBA,
                                             REJECTED_RGBA)
from gpinet_ros.core.geometry import transform_points

INLIER_COLOR = ColorRGBA(**dict(zip('rgba', INLIER_RGBA)))
OUTLIER_COLOR = ColorRGBA(**dict(zip('rgba', OUTLIER_RGBA)))
REJECTED_COLOR = ColorRGBA(**dict(zip('rgba', REJECTED_RGBA)))
REJECTED_NS = 'rejected'


def _line_list(ns: str, color: ColorRGBA, ends: np.ndarray, header: Header,
               width: float) -> Marker:
    m = Marker(header=header, ns=ns, id=0, type=Marker.LINE_LIST, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.scale.x = float(width)
    m.color = color
    m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in ends.reshape(-1, 3)]
    return m


def correspondence_markers(corr: np.ndarray, inlier_mask: np.ndarray,
                           T_target_source: np.ndarray, frame_id: str, stamp: Time,
                           max_lines: int = 500, line_width: float = 0.02) -> MarkerArray:
    """LINE_LIST markers, ns 'inliers' (green) and 'outliers' (red), in the target frame.

    corr: (K, 6) source xyz | target xyz; inlier_mask: (K,) bool. Source endpoints are drawn
    after applying T_target_source, so inlier lines are short when the estimate is right. Each
    namespace holds at most ``max_lines`` lines; a leading DELETEALL clears the last result.
    """
    corr = np.asarray(corr, np.float64).reshape(-1, 6)
    mask = np.asarray(inlier_mask, bool).reshape(-1)
    if len(mask) != len(corr):
        raise ValueError(f'inlier_mask has {len(mask)} entries for {len(corr)} correspondences')
    src = transform_points(np.asarray(T_target_source, np.float64), corr[:, :3])
    header = Header(frame_id=frame_id, stamp=stamp)
    out = MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)])
    for ns, color, idx in (('inliers', INLIER_COLOR, np.flatnonzero(mask)),
                           ('outliers', OUTLIER_COLOR, np.flatnonzero(~mask))):
        idx = evenly_spaced(idx, max_lines)
        if len(idx):
            ends = np.stack([src[idx], corr[idx, 3:]], axis=1)     # (L, 2, 3)
            out.markers.append(_line_list(ns, color, ends, header, line_width))
    return out


def rejected_markers(corr: np.ndarray, T_target_source: np.ndarray, reason: str,
                     frame_id: str, stamp: Time, max_lines: int = 500,
                     line_width: float = 0.02) -> MarkerArray:
    """Markers of a rejected result, all in namespace 'rejected', in the target frame: a
    leading DELETEALL (the last accepted result's lines go), id 0 a LINE_LIST (orange) of at
    most ``max_lines`` correspondences with the source ends under the rejected pose (absent
    when there are none or the pose is not finite), id 1 a TEXT_VIEW_FACING 'rejected: why'
    above the target ends' centroid (the frame origin without correspondences)."""
    corr = np.asarray(corr, np.float64).reshape(-1, 6)
    T = np.asarray(T_target_source, np.float64)
    header = Header(frame_id=frame_id, stamp=stamp)
    out = MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)])
    finite = T.shape == (4, 4) and bool(np.isfinite(T).all())
    if len(corr) and finite:
        idx = evenly_spaced(np.arange(len(corr)), max_lines)
        ends = np.stack([transform_points(T, corr[idx, :3]), corr[idx, 3:]], axis=1)
        out.markers.append(_line_list(REJECTED_NS, REJECTED_COLOR, ends, header, line_width))
    text = Marker(header=header, ns=REJECTED_NS, id=1, type=Marker.TEXT_VIEW_FACING,
                  action=Marker.ADD)
    anchor = corr[:, 3:].mean(axis=0) if len(corr) else np.zeros(3)
    text.pose.position = Point(x=float(anchor[0]), y=float(anchor[1]),
                               z=float(anchor[2]) + 0.5)
    text.pose.orientation.w = 1.0
    text.scale.z = max(0.1, 10.0 * float(line_width))     # text height, metres
    text.color = REJECTED_COLOR
    text.text = ('rejected: ' + (reason or 'no reason given'))[:300]
    out.markers.append(text)
    return out
