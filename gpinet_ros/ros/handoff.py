"""Callback -> worker handoff: a newest-only slot and stamp-based pairing (no rclpy here).

message_filters is not on PyPI, and its ApproximateTime policy would keep queues the node does
not need: the node pairs by ``header.stamp`` itself and hands at most one job to the worker.
"""

from __future__ import annotations

from collections import deque
import threading
from typing import Any


class LatestSlot:
    """Holds at most one job for one worker; a new job replaces a pending one.

    Every job put ends in exactly one place: ``dropped`` (replaced by a newer one before the
    worker took it), ``discarded`` (pending when ``clear`` was called), or taken by the worker:
    ``in_progress`` from ``take`` until the worker calls ``finish``, which it does under the
    same lock as it counts the job's outcome, so that a reader holding that lock and calling
    ``counts`` sees each job in one place at any moment.
    """

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._item: Any = None
        self._in_progress = False
        self.dropped = 0
        self.discarded = 0

    def put(self, item: Any) -> bool:
        """Store ``item``; True when it replaced a job the worker had not taken yet."""
        with self._cv:
            replaced = self._item is not None
            self.dropped += int(replaced)
            self._item = item
            self._cv.notify()
        return replaced

    def take(self, timeout: float) -> Any:
        """The pending job (now in progress) or None after ``timeout`` seconds (so the worker
        can see a stop)."""
        with self._cv:
            if self._item is None:
                self._cv.wait(timeout)
            item, self._item = self._item, None
            self._in_progress = self._in_progress or item is not None
        return item

    def finish(self) -> None:
        """The worker is done with the job it took."""
        with self._cv:
            self._in_progress = False

    def clear(self) -> int:
        """Discard the pending job, if any (counted in ``discarded``); how many were."""
        with self._cv:
            n = int(self._item is not None)
            self._item = None
            self.discarded += n
        return n

    @property
    def pending(self) -> int:
        return int(self._item is not None)

    def counts(self) -> dict[str, int]:
        """pending, in_progress, dropped, discarded: one consistent reading."""
        with self._cv:
            return {'pending': int(self._item is not None),
                    'in_progress': int(self._in_progress),
                    'dropped': self.dropped, 'discarded': self.discarded}


class StampPairer:
    """Pairs source and target messages whose stamps (int ns) differ by at most ``slop_ns``.

    Each side keeps up to ``buffer_size`` unpaired messages (the oldest is evicted and counted
    in ``unpaired``). A message not newer than the last paired one of its side is out of order
    or a duplicate and is refused (``stale``). With ``latch_target`` the newest target is a fixed
    reference and every source pairs with it at once.
    """

    SOURCE, TARGET = 0, 1

    def __init__(self, slop_ns: int, buffer_size: int = 10, latch_target: bool = False) -> None:
        self.slop_ns, self.latch_target = int(slop_ns), latch_target
        self._buffers = (deque(), deque())
        self._buffer_size = buffer_size
        self._last = [-1, -1]
        self._latched: tuple[int, Any] | None = None
        self.unpaired = 0
        self.stale = 0
        self.gap_ns: int | None = None   # last add(): stamp gap to the nearest partner, if any

    def reset(self) -> None:
        for b in self._buffers:
            b.clear()
        self._last = [-1, -1]
        self._latched = None

    @property
    def latched(self) -> Any:
        return None if self._latched is None else self._latched[1]

    def add(self, side: int, stamp_ns: int, item: Any) -> tuple[Any, Any] | None:
        """Offer a message; returns (source, target) when it completes a pair, else None.

        Raises ValueError (the reason) for a stale or duplicate stamp.
        """
        self.gap_ns = None
        latched_map = self.latch_target and side == self.TARGET   # a re-sent map is fine
        if stamp_ns <= self._last[side] and not latched_map:
            self.stale += 1
            kind = 'duplicate' if stamp_ns == self._last[side] else 'out-of-order'
            raise ValueError(f'{kind} stamp {stamp_ns * 1e-9:.9f} s (last paired '
                             f'{self._last[side] * 1e-9:.9f} s)')
        if self.latch_target:
            if side == self.TARGET:
                self._latched = (stamp_ns, item)
                self._last[side] = stamp_ns
                return self._pair_buffered_source()
            if self._latched is None:
                self._push(side, stamp_ns, item)   # wait for the first target
                return None
            self._last[side] = stamp_ns
            return item, self._latched[1]
        other = self._buffers[1 - side]
        best = min(other, key=lambda e: abs(e[0] - stamp_ns), default=None)
        self.gap_ns = None if best is None else abs(best[0] - stamp_ns)
        if best is None or abs(best[0] - stamp_ns) > self.slop_ns:
            self._push(side, stamp_ns, item)
            return None
        while other and other[0][0] <= best[0]:           # older partners can never pair now
            entry = other.popleft()
            self.unpaired += int(entry is not best)
        mine = self._buffers[side]
        while mine and mine[0][0] < stamp_ns:
            mine.popleft()
            self.unpaired += 1
        self._last[side], self._last[1 - side] = stamp_ns, best[0]
        return (item, best[1]) if side == self.SOURCE else (best[1], item)

    def _push(self, side: int, stamp_ns: int, item: Any) -> None:
        buf = self._buffers[side]
        if buf and buf[-1][0] == stamp_ns:              # same stamp again: keep the newer copy
            buf.pop()
        buf.append((stamp_ns, item))
        while len(buf) > self._buffer_size:
            buf.popleft()
            self.unpaired += 1

    def _pair_buffered_source(self) -> tuple[Any, Any] | None:
        src = self._buffers[self.SOURCE]
        if not src:
            return None
        stamp, item = src.pop()                          # the newest waiting source
        self.unpaired += len(src)
        src.clear()
        self._last[self.SOURCE] = stamp
        return item, self._latched[1]


class GapDetector:
    """Counts inputs lost upstream from the gaps between consecutive stamps of one stream.

    The period is the lower quartile of the last ``window`` gaps (right while fewer than three
    in four inputs are lost, and it follows a rate change); a gap of ``k`` periods
    (k >= ``factor``) means round(k) - 1 inputs never arrived. Gaps over ``max_periods``
    periods are a pause of the stream, not losses.
    """

    def __init__(self, window: int = 20, factor: float = 1.5, max_periods: float = 20.0) -> None:
        self._gaps: deque = deque(maxlen=window)
        self._factor, self._max_periods = factor, max_periods
        self._last: int | None = None
        self.missed = 0
        self.period_ns: int | None = None       # once three gaps have been seen
        self.last_gap_ns = 0

    def reset(self) -> None:
        self._gaps.clear()
        self._last, self.period_ns = None, None

    def add(self, stamp_ns: int) -> int:
        """Record a stamp; return how many inputs went missing just before it."""
        last = self._last
        if last is not None and stamp_ns <= last:
            return 0                            # stale: the node counts those itself
        self._last = stamp_ns
        if last is None:
            return 0
        gap, period = stamp_ns - last, self.period_ns
        self.last_gap_ns = gap
        ratio = gap / period if period else 0.0
        if ratio > self._max_periods:
            return 0                            # a pause: keep the period we know
        self._gaps.append(gap)
        if len(self._gaps) >= 3:
            self.period_ns = int(sorted(self._gaps)[len(self._gaps) // 4])   # lower quartile
        if ratio < self._factor:
            return 0
        lost = int(round(ratio)) - 1
        self.missed += lost
        return lost
