"""Node-only settings (topics' QoS, pairing, frames, outputs); the core ignores them.

Plain frozen dataclasses, no rclpy import: params.py turns every leaf into a dotted ROS parameter
(``sync.slop``, ``markers.max_lines``), using ``metadata`` for the range, description and
read-only flag. In the YAML these keys sit at the top of ``ros__parameters``, above the core's
sections.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gpinet_ros.core.config import check_fields

MODES = ('pair', 'odometry')


def _meta(description: str, lo=None, hi=None, read_only: bool = False) -> dict:
    return {'description': description, 'range': None if lo is None else (lo, hi),
            'read_only': read_only}


@dataclass(frozen=True)
class SyncConfig:
    """Stamp-based pairing of source_points with target_points (message_filters stand-in)."""

    slop: float = field(default=0.05, metadata=_meta(
        'pair clouds whose stamps differ by at most this many seconds', 0.0, 3600.0))
    latch_target: bool = field(default=False, metadata=_meta(
        'keep the latest target as a fixed reference (a map) and register every source to it'))
    buffer_size: int = field(default=10, metadata=_meta(
        'clouds kept per input while waiting for a partner', 1, 100, read_only=True))


@dataclass(frozen=True)
class QosConfig:
    """QoS of the input subscriptions."""

    reliable: bool = field(default=False, metadata=_meta(
        'RELIABLE inputs instead of sensor-data BEST_EFFORT', read_only=True))
    depth: int = field(default=5, metadata=_meta('input queue depth', 1, 100, read_only=True))


@dataclass(frozen=True)
class MarkerConfig:
    """The correspondences MarkerArray."""

    enabled: bool = field(default=True, metadata=_meta('publish correspondences markers'))
    max_lines: int = field(default=500, metadata=_meta(
        'cap on lines per namespace (inliers, outliers)', 0, 100000))
    line_width: float = field(default=0.02, metadata=_meta('line width in metres', 0.0, 10.0))


@dataclass(frozen=True)
class NodeConfig:
    """Everything the node needs beyond the core's GPINetConfig."""

    mode: str = field(default='pair', metadata=_meta(
        "'pair' (source_points + target_points) or 'odometry' (points)", read_only=True))
    odom_frame: str = field(default='odom', metadata=_meta('odometry frame (REP 105)'))
    base_frame: str = field(default='', metadata=_meta(
        "odometry child frame; '' = the cloud's frame"))
    publish_tf: bool = field(default=True, metadata=_meta(
        'odometry mode: broadcast odom -> base on /tf (needs tf2_msgs)'))
    publish_aligned: bool = field(default=False, metadata=_meta(
        'pair mode: publish aligned_points (the source cloud in the target frame)'))
    diagnostics_period: float = field(default=1.0, metadata=_meta(
        'seconds between /diagnostics messages', 0.1, 60.0, read_only=True))
    sync: SyncConfig = field(default_factory=SyncConfig)
    qos: QosConfig = field(default_factory=QosConfig)
    markers: MarkerConfig = field(default_factory=MarkerConfig)

    def validate(self) -> 'NodeConfig':
        """Raise ValueError naming the first bad field; return self when valid."""
        if self.mode not in MODES:
            raise ValueError(f'mode = {self.mode!r} is invalid: must be one of {MODES}')
        if not self.odom_frame:
            raise ValueError("odom_frame = '' is invalid: must be a frame name")
        check_fields(self)          # the ranges in the field metadata, as ROS enforces them
        return self
