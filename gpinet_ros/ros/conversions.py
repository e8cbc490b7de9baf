"""PointCloud2 <-> numpy and 4x4 <-> geometry messages, without sensor_msgs_py or tf2.

Reading a cloud needs no ROS and lives in gpinet_ros/core/pointcloud2.py (gpinet-odometry
reads rosbag2 files with it); its names are re-exported here for the node.
"""

from __future__ import annotations

import array
from typing import Iterable

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Transform, TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from gpinet_ros.core.pointcloud2 import (  # noqa: F401 - the node's and tests' names
    cloud_dtype, cloud_point_times, cloud_to_array, cloud_to_xyz, cloud_to_xyz_organized,
    TIME_FIELDS, XYZ as _XYZ)


# --- numpy -> PointCloud2 ------------------------------------------------------------------------

def xyz_to_cloud(points: np.ndarray, frame_id: str = '', stamp: Time | None = None,
                 dtype: type = np.float32, extra: dict[str, np.ndarray] | None = None,
                 big_endian: bool = False, organized_shape: tuple[int, int] | None = None
                 ) -> PointCloud2:
    """A dense x, y, z (+ float32 ``extra`` scalar fields) PointCloud2 from (N, 3) points.

    ``organized_shape`` = (height, width) writes an organized cloud; ``is_dense`` is False
    when any point is non-finite.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f'points must be (N, 3), got {points.shape}')
    n = points.shape[0]
    height, width = organized_shape or (1, n)
    if height * width != n:
        raise ValueError(f'organized_shape {organized_shape} does not hold {n} points')
    order = '>' if big_endian else '<'
    scalar = np.dtype(dtype).newbyteorder(order)
    datatype = PointField.FLOAT64 if scalar.itemsize == 8 else PointField.FLOAT32
    names = list(_XYZ) + list(extra or {})
    formats = [scalar] * 3 + [np.dtype(np.float32).newbyteorder(order)] * len(extra or {})
    struct = np.empty(n, np.dtype({'names': names, 'formats': formats}))
    for i, name in enumerate(_XYZ):
        struct[name] = points[:, i]
    for name, values in (extra or {}).items():
        struct[name] = np.asarray(values).reshape(n)
    msg = PointCloud2()
    msg.header = Header(frame_id=frame_id, stamp=stamp or Time())
    msg.height, msg.width = int(height), int(width)
    msg.fields = [
        PointField(name=name, offset=struct.dtype.fields[name][1],
                   datatype=datatype if name in _XYZ else PointField.FLOAT32, count=1)
        for name in names]
    msg.is_bigendian = big_endian
    msg.point_step = struct.dtype.itemsize
    msg.row_step = msg.point_step * int(width)
    msg.is_dense = bool(np.isfinite(points).all())
    msg.data = array.array('B', struct.tobytes())
    return msg


# --- rotations, transforms and poses -------------------------------------------------------------

def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def quaternion_to_matrix(q: Iterable[float]) -> np.ndarray:
    """Quaternion (x, y, z, w), normalised here -> (3, 3) rotation."""
    x, y, z, w = np.asarray(list(q), dtype=np.float64) / np.linalg.norm(list(q))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_transform(T: np.ndarray, stamp: Time, frame_id: str,
                        child_frame_id: str) -> TransformStamped:
    """4x4 T_frame_child (maps child points into frame) -> TransformStamped."""
    msg = TransformStamped()
    msg.header = Header(frame_id=frame_id, stamp=stamp)
    msg.child_frame_id = child_frame_id
    t, q = np.asarray(T, np.float64)[:3, 3], matrix_to_quaternion(np.asarray(T)[:3, :3])
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (
        float(v) for v in t)
    (msg.transform.rotation.x, msg.transform.rotation.y, msg.transform.rotation.z,
     msg.transform.rotation.w) = (float(v) for v in q)
    return msg


def transform_to_matrix(msg: TransformStamped | Transform | Pose) -> np.ndarray:
    """TransformStamped, Transform or Pose -> 4x4 float64."""
    if isinstance(msg, TransformStamped):
        msg = msg.transform
    if isinstance(msg, Transform):
        t, r = msg.translation, msg.rotation
    else:
        t, r = msg.position, msg.orientation
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix((r.x, r.y, r.z, r.w))
    T[:3, 3] = (t.x, t.y, t.z)
    return T


def matrix_to_odometry(T: np.ndarray, stamp: Time, frame_id: str, child_frame_id: str,
                       pose_covariance: np.ndarray | None = None) -> Odometry:
    """4x4 pose of child in frame -> nav_msgs/Odometry; covariance (6, 6) in x y z rx ry rz."""
    msg = Odometry()
    msg.header = Header(frame_id=frame_id, stamp=stamp)
    msg.child_frame_id = child_frame_id
    tf = matrix_to_transform(T, stamp, frame_id, child_frame_id).transform
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (tf.translation.x, tf.translation.y,
                                                tf.translation.z)
    p.orientation = tf.rotation
    if pose_covariance is not None:
        cov = np.asarray(pose_covariance, np.float64)
        if cov.shape != (6, 6):
            raise ValueError(f'pose_covariance must be (6, 6), got {cov.shape}')
        msg.pose.covariance = cov.reshape(-1).tolist()
    return msg


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (exact, for pairing and ordering)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))
