"""Node-only settings (topics' QoS, pairing, frames, outputs); the core ignores them.

Plain frozen dataclasses, no rclpy import: params.py turns every leaf into a dotted ROS parameter
(``sync.slop``, ``markers.max_lines``), using the ``_param`` metadata of core/config.py (range,
choices, description, read-only flag). In the YAML these keys sit at the top of
``ros__parameters``, above the core's sections.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpinet_ros.core.config import _param, check_fields

MODES = ('pair', 'odometry')
NODE_NAME = 'gpinet_register'       # the default; remapping (-r __node:=...) renames it


class Topics:
    """The node's relative, remappable topic names; node, launch file and RViz config use these."""

    SOURCE, TARGET, POINTS = 'source_points', 'target_points', 'points'        # inputs
    TRANSFORM, CORRESPONDENCES, ALIGNED = 'transform', 'correspondences', 'aligned_points'
    ODOMETRY = 'odometry'


# What each topic carries, and in which mode it exists (inputs first).
TOPIC_TYPES = {
    Topics.SOURCE: ('sensor_msgs/msg/PointCloud2', 'pair'),
    Topics.TARGET: ('sensor_msgs/msg/PointCloud2', 'pair'),
    Topics.POINTS: ('sensor_msgs/msg/PointCloud2', 'odometry'),
    Topics.TRANSFORM: ('geometry_msgs/msg/TransformStamped', 'pair'),
    Topics.CORRESPONDENCES: ('visualization_msgs/msg/MarkerArray', 'pair'),
    Topics.ALIGNED: ('sensor_msgs/msg/PointCloud2', 'pair'),
    Topics.ODOMETRY: ('nav_msgs/msg/Odometry', 'odometry'),
}
INPUT_TOPICS = (Topics.SOURCE, Topics.TARGET, Topics.POINTS)


@dataclass(frozen=True)
class SyncConfig:
    """Stamp-based pairing of source_points with target_points (message_filters stand-in)."""

    slop: float = _param(0.05, 'pair clouds whose stamps differ by at most this many seconds',
                         0.0, 3600.0)
    latch_target: bool = _param(False, 'keep the latest target as a fixed reference (a map) '
                                       'and register every source to it')
    buffer_size: int = _param(10, 'clouds kept per input while waiting for a partner', 1, 100,
                              read_only=True)


@dataclass(frozen=True)
class QosConfig:
    """QoS of the input subscriptions."""

    reliable: bool = _param(False, 'RELIABLE inputs instead of sensor-data BEST_EFFORT',
                            read_only=True)
    depth: int = _param(5, 'input queue depth', 1, 100, read_only=True)


@dataclass(frozen=True)
class MarkerConfig:
    """The correspondences MarkerArray."""

    enabled: bool = _param(True, 'publish correspondences markers')
    max_lines: int = _param(500, 'cap on lines per namespace (inliers, outliers)', 0, 100000)
    line_width: float = _param(0.02, 'line width in metres', 0.0, 10.0)


@dataclass(frozen=True)
class NodeConfig:
    """Everything the node needs beyond the core's GPINetConfig."""

    mode: str = _param('pair', "'pair' (source_points + target_points) or 'odometry' (points)",
                       choices=MODES, read_only=True)
    odom_frame: str = _param('odom', 'odometry frame (REP 105)')
    base_frame: str = _param('', "odometry child frame, e.g. base_link; '' = the cloud's frame")
    sensor_to_base: str = _param(
        '', "pose of the cloud frame in base_frame, 'x y z roll pitch yaw' (m, rad) or "
            "'x y z qx qy qz qw'; '' = look it up on TF (tf2_ros; without it /tf_static "
            "read directly, needs tf2_msgs), else identity")
    publish_tf: bool = _param(False, 'odometry mode: broadcast odom -> child frame on /tf '
                                     '(needs tf2_msgs); off by default so that a sensor frame '
                                     'never gets a second parent')
    publish_aligned: bool = _param(False, 'pair mode: publish aligned_points (the source cloud '
                                          'in the target frame)')
    diagnostics_period: float = _param(1.0, 'seconds between /diagnostics messages', 0.1, 60.0,
                                       read_only=True)
    sync: SyncConfig = field(default_factory=SyncConfig)
    qos: QosConfig = field(default_factory=QosConfig)
    markers: MarkerConfig = field(default_factory=MarkerConfig)

    def validate(self) -> 'NodeConfig':
        """Raise ValueError naming the first bad field; return self when valid."""
        if not self.odom_frame:
            raise ValueError("odom_frame = '' is invalid: must be a frame name")
        check_fields(self)          # ranges and choices in the field metadata, as ROS enforces
        pose_matrix(self.sensor_to_base)
        return self


def pose_matrix(text: str) -> np.ndarray | None:
    """4x4 T_base_sensor of a ``sensor_to_base`` text; None for ''; ValueError when malformed.

    6 numbers: x y z roll pitch yaw (fixed axes X, Y, Z, REP 103); 7: x y z qx qy qz qw.
    """
    if not text.strip():
        return None
    bad = (f"sensor_to_base = {text!r} is invalid: must be 'x y z roll pitch yaw' or "
           "'x y z qx qy qz qw'")
    try:
        v = [float(x) for x in text.replace(',', ' ').split()]
    except ValueError:
        raise ValueError(bad) from None
    if len(v) not in (6, 7) or not np.isfinite(v).all():
        raise ValueError(bad)
    T = np.eye(4)
    T[:3, 3] = v[:3]
    if len(v) == 6:
        (cr, cp, cy), (sr, sp, sy) = np.cos(v[3:]), np.sin(v[3:])
        T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]]
        return T
    q = np.array(v[3:])
    if np.linalg.norm(q) < 1e-9:
        raise ValueError(bad + ' (zero quaternion)')
    x, y, z, w = q / np.linalg.norm(q)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    return T
