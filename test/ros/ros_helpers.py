"""Helpers for the ROS tests: DDS domain per run, rclpy context, probe node, QoS, diagnostics.

Not a conftest.py on purpose: test/unit modules import names from test/conftest.py as
`conftest`, which a second conftest module would shadow. Test modules import the fixture
`ros_context` from here.
"""

import os
from pathlib import Path
import time

import pytest

# Before any rclpy.init(): one DDS domain per test run, loopback only.
os.environ['ROS_DOMAIN_ID'] = str(10 + os.getpid() % 200)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('AMENT_PREFIX_PATH', os.environ.get('VIRTUAL_ENV', ''))

REPO = Path(__file__).resolve().parents[2]
# The probe is "the driver" of the README: it gets the large-message profile too (the node
# processes apply it themselves; clean_env() drops it to show that they do).
os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                      str(REPO / 'config' / 'fastdds_large_messages.xml'))
START_TIMEOUT = 90.0     # torch + Open3D import on a busy 2-core machine
RESULT_TIMEOUT = 60.0


class Probe:
    """A node in the test process: collects messages per topic and waits with deadlines."""

    def __init__(self, name: str) -> None:
        import rclpy

        self.rclpy = rclpy
        self.node = rclpy.create_node(name)
        self.inbox: dict[str, list] = {}

    def collect(self, msg_type, topic: str, qos=10) -> list:
        box = self.inbox.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def spin_until(self, predicate, timeout: float, what: str = 'condition'):
        """Spin until predicate() is truthy; return its value or fail after ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout:.0f} s waiting for {what}')
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def call(self, client, request, timeout: float = 20.0):
        self.spin_until(lambda: client.service_is_ready(), timeout, f'service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'response of {client.srv_name}')
        return future.result()


def reliable_qos(depth: int = 10):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def diagnostics_values(msg, node: str = 'gpinet_register') -> dict:
    """{key: value} of a node's status in a DiagnosticArray (empty when absent); ``node`` is
    its fully qualified name without the leading slash (``car1/lidar_odom``)."""
    for s in msg.status:
        if s.name == f'{node}: registration':
            return dict({kv.key: kv.value for kv in s.values}, level=s.level, message=s.message)
    return {}


def clean_env(**extra: str) -> dict:
    """os.environ without any Fast DDS profile setting: what a user's shell has."""
    env = {k: v for k, v in os.environ.items() if k not in (
        'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
        'GPINET_FASTDDS_DEFAULTS')}
    env.update(PYTHONPATH=str(REPO), PYTHONUNBUFFERED='1', **extra)
    return env


def log_lines(path, *words: str, level: str = '') -> list[str]:
    """Lines of a node log containing every word (and ``[LEVEL]`` when given)."""
    text = Path(path).read_text()
    return [x for x in text.splitlines()
            if all(w in x for w in words) and (not level or f'[{level}]' in x)]


@pytest.fixture(scope='session')
def ros_context():
    """The default rclpy context; each importing module gets this fixture, so init once."""
    rclpy = pytest.importorskip('rclpy')
    if not rclpy.ok():
        rclpy.init()
    yield rclpy
    rclpy.try_shutdown()


def record_row(group: str, case: str, expected: str, observed: str) -> None:
    """Append one row of the bad-input matrix to $GPINET_BAD_INPUT_ROWS (JSON lines), if set.

    benchmarks/bad_input_table.py sets it, runs the tests and renders doc/bad_input.md from the
    rows, so the table always shows what a run actually observed. A no-op otherwise.
    """
    import json

    path = os.environ.get('GPINET_BAD_INPUT_ROWS')
    if not path:
        return
    row = {'group': group, 'case': case, 'expected': expected,
           'observed': ' '.join(str(observed).split())}
    with open(path, 'a') as f:
        f.write(json.dumps(row) + '\n')


def serve_pair_node(name: str, overrides: dict, log, params: str = 'indoor.yaml'):
    """Generator for a module fixture: the node in pair mode (config/<params> + overrides) as
    its own process and a probe with source/target publishers and transform, correspondences,
    aligned_points and /diagnostics collectors; yields the probe, then stops the node and
    asserts exit code 0."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TransformStamped
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    from gpinet_ros.ros.process import node_command, start_node

    proc = start_node(node_command(REPO / 'config' / params,
                                   {'qos.reliable': True, **overrides}), log_path=log)
    probe = Probe(name)
    qos = reliable_qos()
    probe.src = probe.node.create_publisher(PointCloud2, 'source_points', qos)
    probe.tgt = probe.node.create_publisher(PointCloud2, 'target_points', qos)
    probe.transforms = probe.collect(TransformStamped, 'transform')
    probe.markers = probe.collect(MarkerArray, 'correspondences')
    probe.aligned = probe.collect(PointCloud2, 'aligned_points')
    probe.diags = probe.collect(DiagnosticArray, '/diagnostics')
    yield from serve_probe(proc, probe, log, lambda: (
        probe.src.get_subscription_count() and probe.tgt.get_subscription_count()
        and probe.node.count_publishers('transform')), 'node discovery')


def serve_probe(proc, probe, log, ready, what):
    """Generator for a fixture: waits until the node process is ready (or has exited), yields
    the probe, then stops the node and asserts exit code 0."""
    from gpinet_ros.ros.process import stop_node

    probe.proc, probe.log = proc, log
    try:
        probe.spin_until(lambda: proc.poll() is not None or ready(), START_TIMEOUT, what)
        assert proc.poll() is None, log.read_text()[-2000:]
        yield probe
    finally:
        probe.node.destroy_node()
        code = stop_node(proc)
    assert code == 0, f'exit code {code}\n{log.read_text()[-3000:]}'
