"""Deterministic effort: the escalation budget counts attempts, so a busy machine decides as a
quiet one does; wall-clock time only caps, and says so."""

import subprocess
import sys

import numpy as np
import pytest

from gpinet_ros.core.config import profile_config, with_overrides
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.learning import verification_sets as sets

# a bundled MulRan pair (test split) that verifies only at the fourth escalation step
# (first, rivals, mutual, seeds, keypoints): a wall-clock budget cut it on a loaded machine
PAIR = 'mulran/8_to_1'


@pytest.fixture(scope='module')
def escalating_pair():
    reg = Registrator(profile_config('outdoor'))
    pair = next(iter(sets.labelled_pairs('outdoor', 'test', {PAIR})))
    return reg, reg.features(pair.src), reg.features(pair.tgt)


def _busy(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def test_same_decision_with_two_busy_processes_beside_it(escalating_pair):
    reg, src, tgt = escalating_pair
    quiet = reg.register_features(src, tgt)
    assert len(quiet.attempts) >= 3, quiet.attempts        # the decision needs escalation
    burners = _busy(2)
    try:
        busy = reg.register_features(src, tgt)
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert (busy.success, busy.attempts, busy.message) == (
        quiet.success, quiet.attempts, quiet.message)
    # small_gicp's multi-threaded sums may add up in another order: the last bits only
    np.testing.assert_allclose(busy.transform, quiet.transform, rtol=0, atol=1e-9)
    assert busy.confidence_score == quiet.confidence_score
    assert 'wall-clock cap' not in busy.message


def test_attempt_budget_and_wall_clock_cap(escalating_pair):
    """effort.max_attempts ends the escalation after that many attempts, silently (the
    attempts say what ran); the wall-clock cap ends it with its own reason."""
    reg, src, tgt = escalating_pair
    one = Registrator(with_overrides(reg.config, {'effort.max_attempts': 1}))
    res = one.register_features(src, tgt)
    assert len(res.attempts) == 2 and 'wall-clock cap' not in res.message, res.message
    none = Registrator(with_overrides(reg.config, {'effort.max_attempts': 0}))
    assert none.register_features(src, tgt).attempts == ('first',)
    capped = Registrator(with_overrides(reg.config, {'effort.max_time_ms': 1.0}))
    res = capped.register_features(src, tgt)
    assert res.attempts == ('first',) and not res.success
    assert 'escalation stopped by the wall-clock cap after' in res.message, res.message
    assert '(effort.max_time_ms 1), not run: rivals,mutual,seeds,keypoints' in res.message
