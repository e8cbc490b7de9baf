"""gpinet-player: publish a folder of scans (.bin .pcd .ply .npy) or a rosbag2 as PointCloud2.

    gpinet-player data/kitti_clip/velodyne --topic points --rate 10 --frame-id velodyne
    gpinet-player my_bag/ --bag-topic /velodyne_points --topic points        # bag timing

Folder scans are stamped with the time of publication; bag messages keep their stamps unless
--restamp. The publisher is RELIABLE by default, which also matches best-effort subscribers;
--best-effort gives the sensor-data QoS. Waits (with a deadline) for a subscriber first.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time
from typing import Iterator

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from gpinet_ros.core.io import read_points, SUFFIXES
from gpinet_ros.ros.conversions import xyz_to_cloud

_CLOUD_TYPE = 'sensor_msgs/msg/PointCloud2'


def scan_files(folder: str | Path) -> list[Path]:
    """Scan files of a folder in name order; ValueError when there are none."""
    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in SUFFIXES)
    if not files:
        raise ValueError(f'{folder}: no {"/".join(SUFFIXES)} files')
    return files


def folder_clouds(folder: str | Path, frame_id: str) -> Iterator[tuple[str, PointCloud2]]:
    """(name, cloud) per scan file; the stamp is set when published."""
    for path in scan_files(folder):
        yield path.name, xyz_to_cloud(read_points(path), frame_id)


def bag_clouds(bag: str | Path, topic: str = '') -> Iterator[tuple[int, PointCloud2]]:
    """(bag time ns, cloud) of one PointCloud2 topic of a rosbag2 (sqlite3 or mcap)."""
    from rosbags.rosbag2 import Reader     # deferred: folder playback does not need it

    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.msgtype == _CLOUD_TYPE
                 and (not topic or c.topic == topic)]
        if not conns:
            have = ', '.join(f'{c.topic} ({c.msgtype})' for c in reader.connections) or 'none'
            raise ValueError(f'{bag}: no PointCloud2 topic {topic!r} (topics: {have})')
        for _, t_ns, raw in reader.messages(connections=conns[:1]):
            yield t_ns, deserialize_message(raw, PointCloud2)


class Player(Node):
    """Publishes clouds on one topic, paced by a rate or by the bag's own timing."""

    def __init__(self, topic: str, reliable: bool = True) -> None:
        super().__init__('gpinet_player')
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        self.publisher = self.create_publisher(PointCloud2, topic, qos)

    def wait_for_subscribers(self, count: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self.publisher.get_subscription_count() < count:
            if time.monotonic() > deadline:
                return False
            rclpy.spin_once(self, timeout_sec=0.05)
        return True

    def publish(self, msg: PointCloud2, restamp: bool = True) -> None:
        if restamp:
            msg.header.stamp = self.get_clock().now().to_msg()
        self.publisher.publish(msg)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='gpinet-player', description=__doc__.split('\n')[0])
    p.add_argument('source', help='folder of scans or a rosbag2 directory/file')
    p.add_argument('--topic', default='points', help='output topic (default: points)')
    p.add_argument('--rate', type=float, default=-1.0,
                   help='messages per second; 0 = bag timing (default: 10 for folders, bag '
                        'timing for bags)')
    p.add_argument('--frame-id', default='velodyne', help='frame of folder scans')
    p.add_argument('--bag-topic', default='', help='PointCloud2 topic in the bag (first one)')
    p.add_argument('--restamp', action='store_true', help='stamp bag messages with now')
    p.add_argument('--loop', action='store_true', help='play again until Ctrl-C')
    p.add_argument('--best-effort', action='store_true', help='sensor-data QoS publisher')
    p.add_argument('--wait', type=float, default=10.0,
                   help='seconds to wait for a subscriber (0 = do not wait)')
    return p


def _play_once(player: Player, args: argparse.Namespace) -> int:
    is_bag = not Path(args.source).is_dir() or (Path(args.source) / 'metadata.yaml').exists()
    rate = args.rate if args.rate >= 0 else (0.0 if is_bag else 10.0)
    items = (bag_clouds(args.source, args.bag_topic) if is_bag
             else folder_clouds(args.source, args.frame_id))
    sent, t_first, bag_first = 0, None, None
    for key, msg in items:
        now = time.monotonic()
        if t_first is None:
            t_first, bag_first = now, key
        if rate > 0:
            due = t_first + sent / rate
        else:   # bag timing: keep the recorded spacing
            due = t_first + ((key - bag_first) * 1e-9 if is_bag else 0.0)
        while time.monotonic() < due:
            rclpy.spin_once(player, timeout_sec=min(0.05, max(due - time.monotonic(), 0.0)))
        player.publish(msg, restamp=not is_bag or args.restamp)
        sent += 1
        player.get_logger().info(f'published {key} ({msg.width * msg.height} points)')
    return sent


def main(argv: list[str] | None = None) -> int:
    args, ros_args = build_parser().parse_known_args(argv)
    rclpy.init(args=[sys.argv[0]] + ros_args)
    player = Player(args.topic, reliable=not args.best_effort)
    code = 0
    try:
        if args.wait > 0 and not player.wait_for_subscribers(1, args.wait):
            player.get_logger().warning(f'no subscriber on {args.topic} after {args.wait} s; '
                                        'publishing anyway')
        while True:
            _play_once(player, args)
            if not args.loop:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        player.get_logger().error(str(exc))
        code = 1
    finally:
        player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
