"""gpinet-player: publish a folder of scans (.bin .pcd .ply .npy) or a rosbag2 as PointCloud2.

    gpinet-player data/kitti_clip/velodyne --topic points --rate 10 --frame-id velodyne
    gpinet-player my_bag/ --bag-topic /velodyne_points --topic points        # bag timing

Folder scans are stamped like a sensor's: the start time plus n / rate (the schedule, so a late
wake-up never looks like a lost scan downstream); bag messages keep their stamps unless
--restamp. The schedule runs on across --loop wrap-arounds. The publisher is RELIABLE by
default, which also matches best-effort subscribers; --best-effort gives the sensor-data QoS.
Waits (with a deadline) for a subscriber first, and at the end until every reliable subscriber
has acknowledged the last scan (then lingers briefly for best-effort ones). Like the node, it
applies the shipped Fast DDS large-message profile unless FASTRTPS_DEFAULT_PROFILES_FILE is set.
Per-scan lines are DEBUG (`--ros-args --log-level debug`); one summary line at the end.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
import sys
import time
from typing import Iterator

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from gpinet_ros.core.io import read_points
from gpinet_ros.offline.sources import bag_messages, is_rosbag, scan_files
from gpinet_ros.ros.conversions import ns_to_stamp, xyz_to_cloud
from gpinet_ros.ros.transport import apply_transport_profile


def folder_clouds(folder: str | Path, frame_id: str) -> Iterator[tuple[str, PointCloud2]]:
    """(name, cloud) per scan file; the stamp is set when published."""
    for path in scan_files(folder):
        yield path.name, xyz_to_cloud(read_points(path), frame_id)


def bag_clouds(bag: str | Path, topic: str = '') -> Iterator[tuple[int, PointCloud2]]:
    """(bag time ns, cloud) of one PointCloud2 topic of a rosbag2 (sqlite3 or mcap): `topic`,
    else the first one."""
    for t_ns, raw, _ in bag_messages(bag, topic, first=True):
        yield t_ns, deserialize_message(raw, PointCloud2)


class Player(Node):
    """Publishes clouds on one topic, paced by a rate or by the bag's own timing."""

    def __init__(self, topic: str, reliable: bool = True) -> None:
        super().__init__('gpinet_player')
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        self.publisher = self.create_publisher(PointCloud2, topic, qos)

    def wait_for_subscribers(self, count: int, timeout: float, settle: float = 0.5) -> bool:
        """Wait for ``count`` subscribers, then ``settle`` seconds: the subscriber matches us
        a moment after we see it, and a best-effort one drops what comes before."""
        deadline = time.monotonic() + timeout
        while self.publisher.get_subscription_count() < count:
            if time.monotonic() > deadline:
                return False
            rclpy.spin_once(self, timeout_sec=0.05)
        end = time.monotonic() + settle
        while time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.05)
        return True

    def publish(self, msg: PointCloud2, stamp_ns: int | None = None) -> None:
        """Publish, stamped ``stamp_ns`` (ROS time) when given, else as recorded."""
        if stamp_ns is not None:
            msg.header.stamp = ns_to_stamp(stamp_ns)
        self.publisher.publish(msg)

    def flush(self, timeout: float, linger: float = 0.5) -> bool:
        """Wait until reliable subscribers have acknowledged everything, then linger for
        best-effort ones (they do not acknowledge); False when the wait timed out."""
        acked = self.publisher.wait_for_all_acked(Duration(seconds=timeout))
        end = time.monotonic() + linger
        while time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.05)
        return acked


@dataclass
class Schedule:
    """Publication times (monotonic) and stamps (ROS ns) of a paced stream, across loops."""

    rate: float                 # messages per second; 0 = the bag's own spacing
    t0: float = 0.0             # monotonic time of message 0
    stamp0: int = 0             # ROS time of message 0
    sent: int = 0
    bag_offset: float = 0.0     # seconds of bag time before the current loop
    bag_first: int | None = None
    bag_last: int | None = None
    t_last: float = 0.0         # monotonic time of the latest publication


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='gpinet-player', description=__doc__.split('\n')[0])
    p.add_argument('source', help='folder of scans or a rosbag2 directory/file')
    p.add_argument('--topic', default='points', help='output topic (default: points)')
    p.add_argument('--rate', type=float, default=-1.0,
                   help='messages per second; 0 = bag timing (default: 10 for folders, bag '
                        'timing for bags)')
    p.add_argument('--frame-id', default='velodyne', help='frame of folder scans')
    p.add_argument('--bag-topic', default='', help='PointCloud2 topic in the bag (first one)')
    p.add_argument('--restamp', action='store_true',
                   help='stamp bag messages by the schedule (start time + bag offset)')
    p.add_argument('--loop', action='store_true', help='play again until Ctrl-C')
    p.add_argument('--best-effort', action='store_true', help='sensor-data QoS publisher')
    p.add_argument('--wait', type=float, default=10.0,
                   help='seconds to wait for a subscriber (0 = do not wait)')
    return p


def _play_once(player: Player, args: argparse.Namespace, sched: Schedule) -> int:
    """One pass over the source, paced by ``sched`` (which carries over to the next loop)."""
    is_bag = is_rosbag(args.source)
    items = (bag_clouds(args.source, args.bag_topic) if is_bag
             else folder_clouds(args.source, args.frame_id))
    sent, loop_first = 0, None
    for key, msg in items:
        if sched.sent == 0:
            sched.t0, sched.stamp0 = time.monotonic(), player.get_clock().now().nanoseconds
        if sched.rate > 0:
            offset = sched.sent / sched.rate
        elif is_bag:    # bag timing: the recorded spacing, loops back to back one period apart
            loop_first = key if loop_first is None else loop_first
            offset = sched.bag_offset + (key - loop_first) * 1e-9
            sched.bag_last = key
        else:           # a folder at rate 0: as fast as possible
            offset = time.monotonic() - sched.t0
        due = sched.t0 + offset
        while time.monotonic() < due:
            rclpy.spin_once(player, timeout_sec=min(0.05, max(due - time.monotonic(), 0.0)))
        restamp = not is_bag or args.restamp
        player.publish(msg, sched.stamp0 + int(offset * 1e9) if restamp else None)
        sched.sent += 1
        sched.t_last = time.monotonic()
        sent += 1
        player.get_logger().debug(f'published {key} ({msg.width * msg.height} points)')
    if sched.rate <= 0 and loop_first is not None and sent:
        span = (sched.bag_last - loop_first) * 1e-9
        sched.bag_offset += span + span / max(sent - 1, 1)
    return sent


def main(argv: list[str] | None = None) -> int:
    args, ros_args = build_parser().parse_known_args(argv)
    transport = apply_transport_profile()               # before rclpy.init makes a participant
    rclpy.init(args=[sys.argv[0]] + ros_args)
    player = Player(args.topic, reliable=not args.best_effort)
    log = player.get_logger()
    log.info(transport)
    sched = Schedule(args.rate if args.rate >= 0 else (0.0 if is_rosbag(args.source) else 10.0))
    code, loops = 0, 0
    try:
        if args.wait > 0 and not player.wait_for_subscribers(1, args.wait):
            log.warning(f'no subscriber on {player.publisher.topic_name} after {args.wait} s; '
                        'publishing anyway')
        while True:
            if not _play_once(player, args, sched):
                break
            loops += 1
            if not args.loop:
                break
        if not player.flush(args.wait if args.wait > 0 else 5.0):
            log.warning('the last scan was not acknowledged by every reliable subscriber')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        log.error(str(exc))
        code = 1
    finally:
        if sched.sent:
            took = sched.t_last - sched.t0
            rate = (sched.sent - 1) / took if took > 0 and sched.sent > 1 else 0.0
            text = (f'published {sched.sent} clouds on {player.publisher.topic_name} in '
                    f'{took:.1f} s ({rate:.2f} Hz, {loops} pass(es))')
            try:
                log.info(text)
            except Exception:  # noqa: BLE001 - logging is gone after an external shutdown
                print(text, file=sys.stderr)
        player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
