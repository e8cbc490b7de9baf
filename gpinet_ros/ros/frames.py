"""T_base_sensor for odometry of a robot's base: a parameter, else TF, else identity.

The odometry pipeline tracks the sensor; with ``base_frame`` set the node publishes the base's
motion T_bs · T_sensor · T_bs⁻¹ (odom frame at the base's first pose), as KISS-ICP's node does.
The sensor's mount is static, so /tf_static holds it. tf2_ros (a ROS install) looks it up on
/tf and /tf_static; tf2_ros is not on PyPI, so without it the node reads /tf_static itself
(``StaticTransforms``), which needs only the tf2_msgs message package; with neither, identity.
"""

from __future__ import annotations

import threading
from typing import Any, Iterable

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from gpinet_ros.core.geometry import invert
from gpinet_ros.ros.conversions import transform_to_matrix
from gpinet_ros.ros.node_config import pose_matrix

# tf2_ros's static listener QoS: a late joiner still gets every latched transform
TF_STATIC_QOS = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           reliability=ReliabilityPolicy.RELIABLE)


class StaticTransforms:
    """The tree of /tf_static transforms (child -> parent, T_parent_child), chained on lookup.

    A frame has one parent (tf2's rule); a newer transform of the same child replaces the
    older one, as a re-latched /tf_static does.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._parent: dict[str, tuple[str, np.ndarray]] = {}

    def add(self, transforms: Iterable[Any]) -> None:
        """geometry_msgs/TransformStamped of a TFMessage (header.frame_id = parent)."""
        with self._lock:
            for t in transforms:
                parent, child = t.header.frame_id.lstrip('/'), t.child_frame_id.lstrip('/')
                if parent and child and parent != child:
                    self._parent[child] = (parent, transform_to_matrix(t))

    def _ancestors(self, frame: str) -> dict[str, np.ndarray]:
        """{ancestor: T_ancestor_frame}, the frame itself included (identity)."""
        out, T = {frame: np.eye(4)}, np.eye(4)
        while frame in self._parent:
            frame, T_parent = self._parent[frame][0], self._parent[frame][1] @ T
            if frame in out:                        # a cycle: tf2 refuses it too
                break
            out[frame] = T = T_parent
        return out

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        """T_target_source (maps source-frame points into target), None if not connected."""
        with self._lock:
            up_t, up_s = self._ancestors(target.lstrip('/')), self._ancestors(source.lstrip('/'))
        common = next((f for f in up_s if f in up_t), None)   # nearest to the source
        return None if common is None else invert(up_t[common]) @ up_s[common]


class BaseFromSensor:
    """Resolves and caches T_base_sensor per (base frame, sensor frame, sensor_to_base)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._key: tuple | None = None
        self._T: np.ndarray | None = None
        self._buffer: Any = None                    # tf2_ros.Buffer, or StaticTransforms
        self._listener: Any = None
        self.assumed = False                        # the cached T is identity for lack of TF

    def prepare(self, base: str, sensor_to_base: str) -> None:
        """Start listening to TF now when it will be needed (base_frame set, sensor_to_base
        empty), so that the latched /tf_static has arrived by the first scan."""
        if base and not sensor_to_base.strip():
            self._listen()

    def get(self, base: str, sensor: str, sensor_to_base: str) -> tuple[np.ndarray | None, str]:
        """(T_base_sensor or None while TF has no transform yet, a note to log once or '')."""
        key = (base, sensor, sensor_to_base)
        if key == self._key:
            return self._T, ''
        note, self.assumed = '', False
        T = np.eye(4) if not base or base == sensor else pose_matrix(sensor_to_base)
        if T is None:
            T, note = self._lookup(base, sensor)
            if T is None:
                return None, ''                     # not cached: look again next scan
        self._key, self._T = key, T
        return T, note

    def _listen(self) -> None:
        """Subscribe once: tf2_ros's listener, else our /tf_static reader (needs tf2_msgs)."""
        if self._buffer is not None:
            return
        try:
            import tf2_ros                          # a ROS install: /tf and /tf_static
        except ImportError:
            pass
        else:
            self._buffer = tf2_ros.Buffer()
            self._listener = tf2_ros.TransformListener(self._buffer, self._node)
            return
        try:
            from tf2_msgs.msg import TFMessage      # a message package; not on PyPI either
        except ImportError:
            return
        self._buffer = StaticTransforms()
        self._listener = self._node.create_subscription(
            TFMessage, '/tf_static', lambda m: self._buffer.add(m.transforms), TF_STATIC_QOS)

    def _lookup(self, base: str, sensor: str) -> tuple[np.ndarray | None, str]:
        self._listen()
        if self._buffer is None:
            self.assumed = True
            return np.eye(4), (f'base_frame {base!r}: sensor_to_base is empty and neither '
                               'tf2_ros nor tf2_msgs is installed, so /tf_static cannot be read '
                               f'and {sensor!r} is taken to be at the base origin (identity); '
                               'set sensor_to_base')
        if isinstance(self._buffer, StaticTransforms):
            T = self._buffer.lookup(base, sensor)
            return (None, '') if T is None else (T, (
                f'base_frame {base!r}: {sensor!r} -> {base!r} from /tf_static (read directly, '
                'tf2_ros is not installed)'))
        import tf2_ros

        try:
            msg = self._buffer.lookup_transform(base, sensor, Time())
        except tf2_ros.TransformException:
            return None, ''
        return transform_to_matrix(msg), ''
