"""PointCloud2 <-> numpy and 4x4 <-> geometry messages, without sensor_msgs_py or tf2.

The cloud reader builds a structured dtype from ``msg.fields`` (only the fields asked for, so
odd extra fields never matter) with ``itemsize = point_step`` and views the message buffer with
``strides = (row_step, point_step)``: no copy until the (N, 3) array is assembled, whatever the
field order, padding, row padding or byte order. Malformed messages raise ValueError with a
one-line reason, so the node can log it and carry on.
"""

from __future__ import annotations

import array
from typing import Iterable, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Transform, TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

# PointField datatype -> numpy scalar type (sensor_msgs/PointField constants 1..8).
_DATATYPES = {
    PointField.INT8: np.int8, PointField.UINT8: np.uint8,
    PointField.INT16: np.int16, PointField.UINT16: np.uint16,
    PointField.INT32: np.int32, PointField.UINT32: np.uint32,
    PointField.FLOAT32: np.float32, PointField.FLOAT64: np.float64,
}
_FLOAT_TYPES = (PointField.FLOAT32, PointField.FLOAT64)
_XYZ = ('x', 'y', 'z')


# --- PointCloud2 -> numpy ------------------------------------------------------------------------

def cloud_dtype(msg: PointCloud2, names: Sequence[str] = _XYZ,
                float_only: bool = True) -> np.dtype:
    """Structured dtype (itemsize = point_step, message byte order) for the named fields.

    Raises ValueError when a field is missing, duplicated, of an unsupported datatype (xyz must
    be FLOAT32 or FLOAT64 when ``float_only``) or does not fit inside ``point_step``.
    """
    by_name: dict[str, PointField] = {}
    for f in msg.fields:
        if f.name in names and f.name in by_name:
            raise ValueError(f'PointCloud2 has field {f.name!r} twice')
        by_name.setdefault(f.name, f)
    order = '>' if msg.is_bigendian else '<'
    formats, offsets = [], []
    for name in names:
        f = by_name.get(name)
        if f is None:
            have = ', '.join(x.name for x in msg.fields) or 'none'
            raise ValueError(f'PointCloud2 has no {name!r} field (fields: {have})')
        if f.datatype not in _DATATYPES or (float_only and f.datatype not in _FLOAT_TYPES):
            raise ValueError(f'PointCloud2 field {name!r} has unsupported datatype {f.datatype}'
                             + (' (need FLOAT32=7 or FLOAT64=8)' if float_only else ''))
        base = np.dtype(_DATATYPES[f.datatype]).newbyteorder(order)
        count = max(int(f.count), 1)        # some drivers write count 0 for a scalar
        fmt = base if count == 1 else np.dtype((base, (count,)))
        if f.offset + fmt.itemsize > msg.point_step:
            raise ValueError(f'PointCloud2 field {name!r} (offset {f.offset}, {fmt.itemsize} '
                             f'bytes) does not fit in point_step {msg.point_step}')
        formats.append(fmt)
        offsets.append(f.offset)
    return np.dtype({'names': list(names), 'formats': formats, 'offsets': offsets,
                     'itemsize': msg.point_step})


def cloud_to_array(msg: PointCloud2, names: Sequence[str] = _XYZ,
                   float_only: bool = True) -> np.ndarray:
    """Zero-copy structured view (height, width) of the named fields of a cloud.

    The view aliases ``msg.data``; copy it before the message is modified. Checks that
    point_step, row_step and the data length agree (the last row's padding may be missing).
    """
    height, width = int(msg.height), int(msg.width)
    dtype = cloud_dtype(msg, names, float_only)
    if height == 0 or width == 0:
        return np.zeros((height, width), dtype)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    if row_step < width * point_step:
        raise ValueError(f'PointCloud2 row_step {row_step} < width {width} x point_step '
                         f'{point_step}')
    data = msg.data
    buf = data if isinstance(data, (bytes, bytearray, memoryview, array.array)) else bytes(data)
    size = memoryview(buf).nbytes
    needed = row_step * (height - 1) + width * point_step
    if size < needed or size > row_step * height:
        raise ValueError(f'PointCloud2 data has {size} bytes, expected {row_step * height} '
                         f'(height {height} x row_step {row_step})')
    return np.ndarray((height, width), dtype, buffer=buf, strides=(row_step, point_step))


def _packed_xyz(view: np.ndarray) -> np.ndarray | None:
    """(height, width, 3) view of x, y, z when they are scalars of one dtype at consecutive
    offsets (every common driver layout), else None. Reading the three axes as one strided
    block is about 10x faster than three structured-field reads of a 120k-point scan."""
    fields = [view.dtype.fields[name] for name in _XYZ]
    base = fields[0][0]
    if base.subdtype is not None or any(f[0] != base for f in fields) or any(
            f[1] != fields[0][1] + i * base.itemsize for i, f in enumerate(fields)):
        return None
    x = view['x']                               # aliases the buffer at x's offset
    return np.lib.stride_tricks.as_strided(x, x.shape + (3,), x.strides + (base.itemsize,),
                                           writeable=False)


def cloud_to_xyz(msg: PointCloud2, skip_nonfinite: bool = True, dtype: type = np.float64,
                 max_points: int = 0) -> np.ndarray:
    """(N, 3) array of a cloud's x, y, z (float32 or float64, any byte order, organized or not).

    Non-finite points (NaN holes of organized clouds, Inf) are dropped when ``skip_nonfinite``.
    ``max_points`` > 0 refuses larger clouds before any memory is touched.
    """
    n = int(msg.width) * int(msg.height)
    if max_points and n > max_points:
        raise ValueError(f'cloud has {n} points, more than the limit of {max_points}')
    view = cloud_to_array(msg, _XYZ)
    packed = _packed_xyz(view)
    if packed is not None:                      # x y z adjacent: one strided (N, 3) read
        out = packed.reshape(-1, 3).astype(dtype)
    else:
        view = view.reshape(-1)
        out = np.empty((view.shape[0], 3), dtype)
        for i, name in enumerate(_XYZ):
            out[:, i] = view[name]              # one strided read per axis, byte swap included
    if skip_nonfinite:
        finite = np.isfinite(out)
        if not finite.all():                    # (a row-wise all(axis=1) costs 10x more)
            out = out.compress(finite[:, 0] & finite[:, 1] & finite[:, 2], axis=0)
    return out


TIME_FIELDS = ('t', 'time', 'timestamp')     # Ouster, Velodyne / Hesai, Livox drivers


def cloud_point_times(msg: PointCloud2) -> np.ndarray | None:
    """Per-point times (float64, the driver's unit) of the rows cloud_to_xyz keeps, from the
    first of TIME_FIELDS the cloud has; None when it has none (deskewing then uses azimuth)."""
    names = {f.name for f in msg.fields}
    name = next((n for n in TIME_FIELDS if n in names), None)
    if name is None:
        return None
    times = cloud_to_array(msg, (name,), float_only=False)[name].reshape(-1).astype(np.float64)
    xyz = cloud_to_array(msg, _XYZ).reshape(-1)
    keep = np.isfinite(xyz['x']) & np.isfinite(xyz['y']) & np.isfinite(xyz['z'])
    return times if keep.all() else times[keep]


def cloud_to_xyz_organized(msg: PointCloud2, dtype: type = np.float64) -> np.ndarray:
    """(height, width, 3) array, non-finite points kept in place (for organized clouds)."""
    view = cloud_to_array(msg, _XYZ)
    out = np.empty(view.shape + (3,), dtype)
    for i, name in enumerate(_XYZ):
        out[..., i] = view[name]
    return out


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
