"""Rate limits and concurrency slots for the routes anyone may call that cost the server most.

A token bucket per client address bounds how often an anonymous client may search by
photo or download an archive; a few slots bound how many photos are described at once,
so a burst of expensive queries waits (or is told to come back) instead of taking every
thread of the server.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager

from moc.errors import ConfigError
from moc.server.ingest import RequestError


class RateLimiter:
    """A token bucket per key: rate_per_s tokens a second, at most burst saved up."""

    def __init__(self, *, rate_per_s: float, burst: int, max_keys: int = 100_000) -> None:
        """A limiter remembering up to max_keys clients (the least recently seen forgotten)."""
        if rate_per_s <= 0 or burst < 1 or max_keys < 1:
            raise ConfigError("rate_per_s must be > 0, burst and max_keys >= 1")
        self.rate_per_s = rate_per_s
        self.burst = burst
        self.max_keys = max_keys
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()  # tokens, when
        self._lock = threading.Lock()

    def wait_s(self, key: str, *, now: float | None = None) -> float:
        """Take a token for key: 0.0 when one was there, else how long until there is one."""
        at = time.monotonic() if now is None else now
        with self._lock:
            tokens, when = self._buckets.pop(key, (float(self.burst), at))
            tokens = min(float(self.burst), tokens + (at - when) * self.rate_per_s)
            if tokens >= 1.0:
                self._buckets[key] = (tokens - 1.0, at)
                wait = 0.0
            else:
                self._buckets[key] = (tokens, at)
                wait = (1.0 - tokens) / self.rate_per_s
            while len(self._buckets) > self.max_keys:
                self._buckets.popitem(last=False)
        return wait

    def check(self, key: str, what: str) -> None:
        """A 429 naming what and when to retry unless key may call now."""
        wait = self.wait_s(key)
        if wait > 0:
            retry = max(1, int(wait + 0.999))
            raise RateLimitedError(
                f"too many {what} requests from {key} without a token; retry in {retry} s "
                "(requests with a lab's token are not limited so)",
                retry_after_s=retry,
            )


class RateLimitedError(RequestError):
    """A 429: the client called too often; retry_after_s says when it may again."""

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        super().__init__(message, status=429)
        self.retry_after_s = retry_after_s


class Slots:
    """At most `count` holders at once; a caller waits up to wait_s, then gets a 503."""

    def __init__(self, count: int, *, wait_s: float, what: str) -> None:
        """count slots for `what` (named in the 503)."""
        if count < 1:
            raise ConfigError(f"slots must be >= 1, got {count}")
        self._semaphore = threading.BoundedSemaphore(count)
        self.wait_s = wait_s
        self.what = what

    @contextmanager
    def held(self) -> Iterator[None]:
        """Hold a slot for the block."""
        if not self._semaphore.acquire(timeout=self.wait_s):
            raise BusyError(
                f"the server is busy with other {self.what}; retry in a few seconds",
                retry_after_s=5,
            )
        try:
            yield
        finally:
            self._semaphore.release()


class BusyError(RequestError):
    """A 503: every slot stayed taken; retry_after_s says when to try again."""

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        super().__init__(message, status=503)
        self.retry_after_s = retry_after_s


class MemoryBudget:
    """Bytes that concurrent jobs may hold together; a job larger than all of it runs alone."""

    def __init__(self, capacity_bytes: int) -> None:
        """A budget of capacity_bytes."""
        if capacity_bytes < 1:
            raise ConfigError(f"a memory budget must be >= 1 byte, got {capacity_bytes}")
        self.capacity_bytes = capacity_bytes
        self._free = capacity_bytes
        self._changed = threading.Condition()

    @contextmanager
    def held(self, size_bytes: int) -> Iterator[None]:
        """Hold size_bytes of the budget (all of it, at most) for the block, waiting for room."""
        need = max(1, min(int(size_bytes), self.capacity_bytes))
        with self._changed:
            self._changed.wait_for(lambda: self._free >= need)
            self._free -= need
        try:
            yield
        finally:
            with self._changed:
                self._free += need
                self._changed.notify_all()
