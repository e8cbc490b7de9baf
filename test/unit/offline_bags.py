"""rosbag2 files for the offline tests, written with rosbags alone (no ROS needed)."""

from pathlib import Path

import numpy as np

CLOUD = 'sensor_msgs/msg/PointCloud2'


def typestore():
    from rosbags.typesys import get_typestore, Stores

    return get_typestore(Stores.ROS2_JAZZY)


def kitti_cloud(store, path: Path, stamp_ns: int, frame_id: str = 'velodyne'):
    """A PointCloud2 (rosbags message) of a KITTI .bin scan: x y z intensity, float32."""
    t = store.types
    raw = np.fromfile(path, dtype=np.uint8)
    n = len(raw) // 16
    fields = [t['sensor_msgs/msg/PointField'](name=name, offset=4 * i, datatype=7, count=1)
              for i, name in enumerate(('x', 'y', 'z', 'intensity'))]
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id)
    return t[CLOUD](header=header, height=1, width=n, fields=fields, is_bigendian=False,
                    point_step=16, row_step=16 * n, data=raw, is_dense=True)


def write_bag(path: Path, storage: str, topics: dict[str, list[Path]], start_ns: int,
              period_ns: int = 10**8, delay_ns: int = 3 * 10**7) -> Path:
    """A rosbag2 ('sqlite3' or 'mcap') with one PointCloud2 topic per entry of `topics`:
    scan n has header stamp start_ns + n * period_ns and is recorded delay_ns later (bag
    time), as a recorder receives it."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    plugin = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for topic, files in topics.items():
            conn = writer.add_connection(topic, CLOUD, typestore=store)
            for n, f in enumerate(files):
                stamp = start_ns + n * period_ns
                writer.write(conn, stamp + delay_ns,
                             store.serialize_cdr(kitti_cloud(store, f, stamp), CLOUD))
    return path
