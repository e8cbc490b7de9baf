"""Where scans come from without ROS: a rosbag2 (sqlite3 or mcap), a KITTI sequence folder or
a folder of scan files, each as a stream of Scan records in order.

Stamps: a bag's clouds keep their header stamps (the bag's receive time when a header stamp is
0); a KITTI sequence reads times.txt when it has one line per scan; otherwise scan n is
stamped n / rate. An unreadable scan is yielded with its reason instead of points, so the
caller can report it and go on.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from gpinet_ros.core.io import read_points, SUFFIXES

CLOUD_TYPE = 'sensor_msgs/msg/PointCloud2'
BAG_SUFFIXES = ('.db3', '.mcap')


@dataclass
class Scan:
    """One scan of a source; `points` is None (and `error` says why) when it is unreadable."""

    index: int                          # position in the source, from 0
    name: str                           # file name, or topic and message number
    stamp: float                        # seconds
    points: np.ndarray | None           # (N, 3) float64
    times: np.ndarray | None = None     # per-point times, for deskewing (bag clouds only)
    error: str = ''


@dataclass
class Source:
    """An opened source: what it is, how many scans, and the scans themselves."""

    kind: str                           # 'rosbag2', 'kitti' or 'folder'
    description: str
    count: int
    scans: Callable[[], Iterator[Scan]]
    calibration: np.ndarray | None = None   # KITTI calib.txt Tr (velodyne -> cam0), 4x4


def scan_files(folder: str | Path) -> list[Path]:
    """Scan files of a folder in name order; ValueError when there are none."""
    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in SUFFIXES)
    if not files:
        raise ValueError(f'{folder}: no {"/".join(SUFFIXES)} files')
    return files


def is_rosbag(path: str | Path) -> bool:
    """A rosbag2 directory (metadata.yaml) or a bag file; a folder of scans is not one."""
    path = Path(path)
    return (path / 'metadata.yaml').exists() if path.is_dir() else \
        path.suffix.lower() in BAG_SUFFIXES or path.suffix.lower() not in SUFFIXES


def bag_cloud_connection(reader, topic: str = '', first: bool = False):
    """The connection of the PointCloud2 topic to read: `topic`, else the only one (the first
    one when `first`). ValueError naming the topics when there is none or the choice is
    ambiguous."""
    clouds = [c for c in reader.connections if c.msgtype == CLOUD_TYPE]
    chosen = [c for c in clouds if not topic or c.topic == topic]
    if not chosen:
        have = ', '.join(f'{c.topic} ({c.msgtype})' for c in reader.connections) or 'none'
        wanted = f'PointCloud2 topic {topic!r}' if topic else 'PointCloud2 topic'
        raise ValueError(f'{reader.path}: no {wanted} (topics: {have})')
    names = sorted({c.topic for c in chosen})
    if len(names) > 1 and not first:
        raise ValueError(f'{reader.path}: {len(names)} PointCloud2 topics '
                         f'({", ".join(names)}): choose one with --topic')
    return [c for c in chosen if c.topic == names[0]] if not first else chosen[:1]


def bag_messages(bag: str | Path, topic: str = '',
                 first: bool = False) -> Iterator[tuple[int, memoryview | bytes, str]]:
    """(bag time ns, serialised message, topic) of one PointCloud2 topic of a rosbag2
    (bag_cloud_connection says which)."""
    with _open_bag(bag) as reader:
        conns = bag_cloud_connection(reader, topic, first)
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield t_ns, raw, conn.topic


@contextmanager
def _open_bag(bag: str | Path):
    """An open rosbags Reader; ValueError with the reason when the bag cannot be read."""
    from rosbags.rosbag2 import Reader, ReaderError     # deferred: folders do not need it

    try:
        reader = Reader(bag)
        reader.open()
    except (ReaderError, OSError, KeyError) as exc:
        raise ValueError(f'{bag}: cannot read the rosbag2 ({exc})') from None
    try:
        yield reader
    finally:
        reader.close()


def _bag_source(bag: Path, topic: str) -> Source:
    with _open_bag(bag) as reader:
        conns = bag_cloud_connection(reader, topic)
        count = sum(c.msgcount for c in conns)
    storage = sorted({p.suffix[1:] for p in ([bag] if bag.is_file() else bag.iterdir())
                      if p.suffix in BAG_SUFFIXES})
    name = conns[0].topic
    return Source('rosbag2', f'rosbag2 {bag} ({", ".join(storage) or "?"}), topic {name}',
                  count, lambda: _bag_scans(bag, name))


def _bag_scans(bag: Path, topic: str) -> Iterator[Scan]:
    from rosbags.typesys import get_typestore, Stores

    from gpinet_ros.core.pointcloud2 import cloud_point_times, cloud_to_xyz

    store = get_typestore(Stores.ROS2_JAZZY)    # PointCloud2 is the same in every ROS 2
    for i, (t_ns, raw, _) in enumerate(bag_messages(bag, topic)):
        name = f'{topic} #{i}'
        try:
            msg = store.deserialize_cdr(raw, CLOUD_TYPE)
            stamp_ns = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
            points = cloud_to_xyz(msg)
            times = cloud_point_times(msg)
        except Exception as exc:  # noqa: BLE001 - a broken message of any kind is one bad scan
            yield Scan(i, name, t_ns * 1e-9, None, error=f'{type(exc).__name__}: {exc}')
            continue
        stamp = (stamp_ns or t_ns) * 1e-9
        if not len(points):
            yield Scan(i, name, stamp, None, error='no finite points')
        else:
            yield Scan(i, name, stamp, points, times)


def _file_scans(files: list[Path], stamps: np.ndarray) -> Iterator[Scan]:
    for i, (path, stamp) in enumerate(zip(files, stamps)):
        try:
            yield Scan(i, path.name, float(stamp), read_points(path))
        except ValueError as exc:
            yield Scan(i, path.name, float(stamp), None, error=str(exc))


def _kitti_times(folder: Path, count: int, rate: float) -> tuple[np.ndarray, str]:
    path = folder / 'times.txt'
    if path.is_file():
        try:
            times = np.loadtxt(path, dtype=np.float64, ndmin=1)
        except ValueError as exc:
            raise ValueError(f'{path}: not one number per line ({exc})') from None
        if len(times) != count:
            raise ValueError(f'{path}: {len(times)} stamps for {count} scans')
        return times, 'stamps from times.txt'
    return np.arange(count) / rate, f'stamps n / {rate:g} Hz'


def read_kitti_calibration(path: Path) -> np.ndarray | None:
    """Tr (velodyne -> cam0) of a KITTI odometry calib.txt as 4x4; None without a Tr line."""
    for line in path.read_text().splitlines():
        key, _, values = line.partition(':')
        if key.strip() == 'Tr':
            T = np.eye(4)
            try:
                T[:3, :] = np.array(values.split(), np.float64).reshape(3, 4)
            except ValueError:
                raise ValueError(f'{path}: Tr is not 12 numbers') from None
            return T
    return None


def open_source(path: str | Path, topic: str = '', rate: float = 10.0) -> Source:
    """Open a rosbag2, a KITTI sequence folder (velodyne/*.bin, optional times.txt and
    calib.txt) or a folder of .ply .pcd .bin .npy scans; ValueError with a one-line reason
    when it is none of them or holds no scans."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f'{path}: no such file or folder')
    if rate <= 0:
        raise ValueError(f'--rate must be positive, got {rate:g}')
    if is_rosbag(path):
        return _bag_source(path, topic)
    if not path.is_dir():
        raise ValueError(f'{path}: not a folder, a rosbag2 or a scan file')
    if (path / 'velodyne').is_dir():
        files = scan_files(path / 'velodyne')
        stamps, how = _kitti_times(path, len(files), rate)
        calib = path / 'calib.txt'
        return Source('kitti', f'KITTI sequence {path}, {how}', len(files),
                      lambda: _file_scans(files, stamps),
                      read_kitti_calibration(calib) if calib.is_file() else None)
    files = scan_files(path)
    stamps = np.arange(len(files)) / rate
    return Source('folder', f'folder {path}, stamps n / {rate:g} Hz', len(files),
                  lambda: _file_scans(files, stamps))
