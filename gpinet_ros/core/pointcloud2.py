"""PointCloud2 -> numpy without ROS: reads any object with the message's fields (an rclpy
message in the node, a rosbags-deserialised one in gpinet-odometry).

The reader builds a structured dtype from ``msg.fields`` (only the fields asked for, so odd
extra fields never matter) with ``itemsize = point_step`` and views the message buffer with
``strides = (row_step, point_step)``: no copy until the (N, 3) array is assembled, whatever the
field order, padding, row padding or byte order. Malformed messages raise ValueError with a
one-line reason, so the node can log it and carry on.
"""

from __future__ import annotations

import array
from typing import Sequence

import numpy as np

# PointField datatype -> numpy scalar type (sensor_msgs/PointField constants INT8 = 1 ...
# FLOAT64 = 8, fixed by the message definition; written out so that no ROS import is needed).
FLOAT32, FLOAT64 = 7, 8
_DATATYPES = {1: np.int8, 2: np.uint8, 3: np.int16, 4: np.uint16, 5: np.int32, 6: np.uint32,
              FLOAT32: np.float32, FLOAT64: np.float64}
_FLOAT_TYPES = (FLOAT32, FLOAT64)
XYZ = ('x', 'y', 'z')


def cloud_dtype(msg, names: Sequence[str] = XYZ,
                float_only: bool = True) -> np.dtype:
    """Structured dtype (itemsize = point_step, message byte order) for the named fields.

    Raises ValueError when a field is missing, duplicated, of an unsupported datatype (xyz must
    be FLOAT32 or FLOAT64 when ``float_only``) or does not fit inside ``point_step``.
    """
    by_name: dict = {}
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


def cloud_to_array(msg, names: Sequence[str] = XYZ,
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
    fields = [view.dtype.fields[name] for name in XYZ]
    base = fields[0][0]
    if base.subdtype is not None or any(f[0] != base for f in fields) or any(
            f[1] != fields[0][1] + i * base.itemsize for i, f in enumerate(fields)):
        return None
    x = view['x']                               # aliases the buffer at x's offset
    return np.lib.stride_tricks.as_strided(x, x.shape + (3,), x.strides + (base.itemsize,),
                                           writeable=False)


def cloud_to_xyz(msg, skip_nonfinite: bool = True, dtype: type = np.float64,
                 max_points: int = 0) -> np.ndarray:
    """(N, 3) array of a cloud's x, y, z (float32 or float64, any byte order, organized or not).

    Non-finite points (NaN holes of organized clouds, Inf) are dropped when ``skip_nonfinite``.
    ``max_points`` > 0 refuses larger clouds before any memory is touched.
    """
    n = int(msg.width) * int(msg.height)
    if max_points and n > max_points:
        raise ValueError(f'cloud has {n} points, more than the limit of {max_points}')
    view = cloud_to_array(msg, XYZ)
    packed = _packed_xyz(view)
    if packed is not None:                      # x y z adjacent: one strided (N, 3) read
        out = packed.reshape(-1, 3).astype(dtype)
    else:
        view = view.reshape(-1)
        out = np.empty((view.shape[0], 3), dtype)
        for i, name in enumerate(XYZ):
            out[:, i] = view[name]              # one strided read per axis, byte swap included
    if skip_nonfinite:
        finite = np.isfinite(out)
        if not finite.all():                    # (a row-wise all(axis=1) costs 10x more)
            out = out.compress(finite[:, 0] & finite[:, 1] & finite[:, 2], axis=0)
    return out


TIME_FIELDS = ('t', 'time', 'timestamp')     # Ouster, Velodyne / Hesai, Livox drivers


def cloud_point_times(msg) -> np.ndarray | None:
    """Per-point times (float64, the driver's unit) of the rows cloud_to_xyz keeps, from the
    first of TIME_FIELDS the cloud has; None when it has none (deskewing then uses azimuth)."""
    names = {f.name for f in msg.fields}
    name = next((n for n in TIME_FIELDS if n in names), None)
    if name is None:
        return None
    times = cloud_to_array(msg, (name,), float_only=False)[name].reshape(-1).astype(np.float64)
    xyz = cloud_to_array(msg, XYZ).reshape(-1)
    keep = np.isfinite(xyz['x']) & np.isfinite(xyz['y']) & np.isfinite(xyz['z'])
    return times if keep.all() else times[keep]


def cloud_to_xyz_organized(msg, dtype: type = np.float64) -> np.ndarray:
    """(height, width, 3) array, non-finite points kept in place (for organized clouds)."""
    view = cloud_to_array(msg, XYZ)
    out = np.empty(view.shape + (3,), dtype)
    for i, name in enumerate(XYZ):
        out[..., i] = view[name]
    return out
