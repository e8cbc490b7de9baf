"""Newest-only slot and stamp pairing (pure Python)."""

import threading

import numpy as np
import pytest

from gpinet_ros.ros.handoff import GapDetector, LatestSlot, StampPairer

S, T = StampPairer.SOURCE, StampPairer.TARGET
MS = 1_000_000


def test_slot_keeps_newest_and_counts_drops():
    slot = LatestSlot()
    assert slot.take(0.01) is None
    assert not slot.put('a') and slot.put('b') and slot.dropped == 1
    assert slot.pending == 1 and slot.take(0.01) == 'b' and slot.pending == 0
    got = []
    t = threading.Thread(target=lambda: got.append(slot.take(5.0)))
    t.start()
    slot.put('c')
    t.join(5.0)
    assert got == ['c']


def test_slot_puts_each_job_in_one_place():
    """dropped, discarded (by clear), pending or in progress (taken, not finished)."""
    slot = LatestSlot()
    assert slot.clear() == 0 and slot.discarded == 0       # nothing pending: nothing lost
    slot.put('a')
    assert slot.clear() == 1
    assert slot.counts() == {'pending': 0, 'in_progress': 0, 'dropped': 0, 'discarded': 1}
    slot.put('b')
    assert slot.take(0.01) == 'b'
    slot.put('c')
    slot.put('d')
    assert slot.counts() == {'pending': 1, 'in_progress': 1, 'dropped': 1, 'discarded': 1}
    slot.finish()
    assert slot.take(0.01) == 'd' and slot.counts()['in_progress'] == 1
    assert slot.take(0.01) is None and slot.counts()['in_progress'] == 1   # still on 'd'
    slot.finish()
    assert slot.counts() == {'pending': 0, 'in_progress': 0, 'dropped': 1, 'discarded': 1}


def test_pairs_within_slop_in_either_order():
    p = StampPairer(50 * MS)
    assert p.add(S, 1000 * MS, 's1') is None
    assert p.add(T, 1030 * MS, 't1') == ('s1', 't1')
    assert p.add(T, 2000 * MS, 't2') is None
    assert p.add(S, 2000 * MS, 's2') == ('s2', 't2')


def test_far_stamps_do_not_pair_and_are_evicted():
    p = StampPairer(10 * MS, buffer_size=2)
    for i in range(4):
        assert p.add(S, (1000 + 100 * i) * MS, f's{i}') is None
    assert p.unpaired == 2
    assert p.add(T, 5000 * MS, 't') is None


def test_out_of_order_and_duplicate_refused():
    p = StampPairer(10 * MS)
    p.add(S, 1000 * MS, 's')
    assert p.add(T, 1000 * MS, 't')
    with pytest.raises(ValueError, match='duplicate'):
        p.add(S, 1000 * MS, 's again')
    with pytest.raises(ValueError, match='out-of-order'):
        p.add(T, 900 * MS, 'old')
    assert p.stale == 2


def test_closest_partner_wins_and_older_ones_go():
    p = StampPairer(100 * MS)
    p.add(T, 1000 * MS, 't1')
    p.add(T, 1060 * MS, 't2')
    assert p.add(S, 1050 * MS, 's') == ('s', 't2')
    assert p.unpaired == 1


def test_latched_target():
    p = StampPairer(0, latch_target=True)
    assert p.add(S, 1 * MS, 'early') is None            # waits for the first map
    assert p.add(T, 0, 'map') == ('early', 'map')
    assert p.add(S, 5 * MS, 's') == ('s', 'map')
    assert p.add(T, 0, 'map2') is None                  # re-sent map (same stamp) accepted
    assert p.add(S, 6 * MS, 's2') == ('s2', 'map2')
    p.reset()
    assert p.latched is None


def test_gap_to_nearest_partner_is_exposed():
    """The node warns with this gap when a cloud has partners, none within the slop."""
    p = StampPairer(50 * MS)
    assert p.add(T, 2000 * MS, 't') is None and p.gap_ns is None      # nothing to pair with
    assert p.add(S, 1000 * MS, 's') is None and p.gap_ns == 1000 * MS
    assert p.add(S, 1990 * MS, 's2') == ('s2', 't') and p.gap_ns == 10 * MS


def test_gap_detector_counts_missing_inputs_against_the_observed_period():
    gaps = GapDetector()
    period = 100 * MS
    jitter = [0, 3, -4, 2, 0, -1]
    stamps = [k * period + j * MS for k, j in zip(range(6), jitter)]
    assert [gaps.add(s) for s in stamps] == [0] * 6          # jitter is not a loss
    assert abs(gaps.period_ns - period) <= 5 * MS
    assert gaps.add(8 * period) == 2 and gaps.last_gap_ns == 8 * period - stamps[-1]  # 6, 7
    assert gaps.add(8 * period) == 0 and gaps.add(5 * period) == 0       # stale: not ours
    assert gaps.add(60 * period) == 0                        # a pause, not 51 losses
    assert gaps.missed == 2
    gaps.reset()
    assert gaps.add(10**12) == 0 and gaps.period_ns is None and gaps.missed == 2


def test_gap_detector_follows_a_rate_change():
    gaps = GapDetector(window=10)
    t = 0
    for _ in range(10):
        t += 100 * MS
        gaps.add(t)
    lost = 0
    for _ in range(20):                                      # the driver drops to 5 Hz
        t += 200 * MS
        lost += gaps.add(t)
    assert gaps.period_ns == 200 * MS and lost <= 8          # until 3 in 4 gaps are 0.2 s


def test_gap_detector_under_heavy_loss():
    """Half the scans lost at random: the lower quartile still finds the 0.1 s period (a
    regular pattern of losses would look like a lower rate: nothing can tell them apart)."""
    rng = np.random.default_rng(0)
    sent = np.arange(600) * 100 * MS
    kept = sent[rng.random(600) > 0.5]
    gaps = GapDetector()
    for stamp in kept:
        gaps.add(int(stamp))
    truth = (kept[-1] - kept[0]) // (100 * MS) + 1 - len(kept)
    assert gaps.period_ns == 100 * MS and abs(gaps.missed - truth) <= 0.05 * truth
