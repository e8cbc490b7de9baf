"""Faults: unusable weights files refuse startup with one line; a worker exception is survived.

The weights cases start the node as its own process (all four at once, they only differ in the
file); the worker fault is injected in-process by replacing the node's Registrator method (no
test hook in production code). The fallback_to_nsm case runs in test_node_bad_input.py, whose
node starts with a corrupt weights file.
"""

import os
from pathlib import Path
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import record_row, REPO  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


class Marker:
    """Unpickling this would call open(path, 'w'): the file must never appear."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (self.path, 'w'))


class Custom:
    """A plain custom class instance (a global weights_only loading must refuse)."""

    def __init__(self) -> None:
        self.value = 42


def _weights_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    import torch

    from gpinet_ros.core.model import GPINet, ModelConfig, save_weights
    from gpinet_ros.core.model.weights import FORMAT, VERSION

    good = save_weights(tmp / 'good.pt', GPINet(ModelConfig(channels=16, num_layers=2,
                                                            max_seeds=8, k1=10, k2=6)))
    data = good.read_bytes()
    (tmp / 'truncated.pt').write_bytes(data[: len(data) // 2])
    (tmp / 'corrupt.pt').write_bytes(bytes(np.random.default_rng(0).integers(
        0, 256, len(data), dtype=np.uint8)))
    torch.save({'format': FORMAT, 'version': VERSION, 'obj': Custom(),
                'model_config': {}, 'state_dict': {}, 'meta': {'m': Marker(
                    str(tmp / 'PWNED'))}}, tmp / 'pickle.pt')
    return {'missing': (tmp / 'nope.pt', 'not found'),
            'truncated': (tmp / 'truncated.pt', 'truncated or corrupt'),
            'corrupt': (tmp / 'corrupt.pt', 'truncated or corrupt'),
            'pickle payload': (tmp / 'pickle.pt', 'refused')}


def test_unusable_weights_refuse_to_start_with_one_line(tmp_path):
    from gpinet_ros.ros.process import node_command

    cases = _weights_files(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = {}
    for name, (path, _) in cases.items():       # in parallel: each pays the torch import
        cmd = node_command(REPO / 'config' / 'indoor.yaml', {
            'estimator.method': 'gpinet', 'estimator.weights': str(path)})
        procs[name] = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, text=True,
                                       start_new_session=True)
    for name, proc in procs.items():
        out, _ = proc.communicate(timeout=180)
        lines = [x for x in out.splitlines() if 'cannot start' in x]
        assert proc.returncode == 1, (name, out)
        assert len(lines) == 1 and cases[name][1] in lines[0], (name, out)
        assert 'Traceback' not in out, (name, out)
        record_row('faults', f'{name} weights file (estimator.method gpinet)',
                   'refuses to start: one line, exit code non-zero',
                   f'exit {proc.returncode}: ' + lines[0].split(']: ', 1)[-1].replace(
                       str(tmp_path) + '/', ''))
    assert not (tmp_path / 'PWNED').exists(), 'the pickle payload was executed'


def test_worker_exception_is_logged_and_node_keeps_serving(ros_context, threedmatch_pair,
                                                           capfd):
    from rclpy.parameter import Parameter

    from gpinet_ros.ros.conversions import ns_to_stamp, xyz_to_cloud
    from gpinet_ros.ros.handoff import StampPairer
    from gpinet_ros.ros.node import GPINetNode

    # a preset: under auto the first pair would replace the patched registrator
    node = GPINetNode(parameter_overrides=[Parameter('markers.enabled', value=False),
                                           Parameter('profile', value='indoor')])
    try:
        real = node._registrator.register_features
        calls = []

        def faulty(*args, **kwargs):            # the injected fault: first call only
            calls.append(1)
            if len(calls) == 1:
                raise RuntimeError('injected fault')
            return real(*args, **kwargs)

        node._registrator.register_features = faulty
        src, tgt, _ = threedmatch_pair

        def feed(sec):
            for side, pts, frame in ((StampPairer.TARGET, tgt, 'cam_tgt'),
                                     (StampPairer.SOURCE, src, 'cam_src')):
                node._on_pair_input(side, xyz_to_cloud(pts, frame, ns_to_stamp(sec * 10 ** 9)))

        def wait(pred, what, timeout=60.0):
            deadline = time.monotonic() + timeout
            while not pred():
                assert time.monotonic() < deadline, f'timed out waiting for {what}'
                time.sleep(0.05)

        feed(1)
        wait(lambda: node._stats['errors'] == 1, 'the worker error')
        assert 'internal error: RuntimeError: injected fault' in node._last['message']
        feed(2)
        wait(lambda: node._stats['published'] == 1, 'a published result after the fault')
        assert node._worker.is_alive() and node._stats['errors'] == 1
    finally:
        node.destroy_node()
    err = capfd.readouterr().err
    lines = [x for x in err.splitlines() if 'worker exception' in x]
    assert len(lines) == 1, err[-2000:]
    assert 'cam_src@1.000000000' in lines[0] and 'in faulty' in lines[0]
    assert 'keeps serving' in lines[0]
    record_row('faults', 'exception inside the worker (injected RuntimeError)',
               'logged with context, node keeps serving',
               lines[0].split(']: ', 1)[-1] + '; the next pair was registered and published')
