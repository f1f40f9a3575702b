"""The ros_shim endpoint's bounds on one client: sizes, deadlines, connections, request rate.

Kept apart from the transport that enforces them so that the figures (and the token bucket)
can be read, tested and quoted in docs/course-compatibility.md on their own.
"""

from __future__ import annotations

import threading
import time

# Bounds on what one client can make the endpoint read, hold or do. Course requests are a few
# hundred bytes with a handful of headers; every bound is far above that and far below what
# would let one client exhaust memory or threads.
MAX_TARGET = 8192            # bytes of request target (path + query): 414 beyond
MAX_REQUEST_LINE = MAX_TARGET + 64   # bytes read for the request line at most (+ method, version)
MAX_BODY = 65536             # bytes of a request body: 413 beyond
MAX_HEADERS = 100            # header lines: 431 beyond
MAX_HEADER_LINE = 8192       # bytes of one header line: 431 beyond
MAX_HEADER_BYTES = 32768     # bytes of all header lines together: 431 beyond
MAX_CONNECTIONS = 256        # default of `max_connections`: open connections (= threads) at most;
                             # the course opens a connection per poll, ~10 at a time
READ_TIMEOUT_S = 10.0        # default of `read_timeout`: a request's head and body must arrive
                             # within it, and an idle keep-alive connection is closed after it,
                             # so a stalled or trickling client cannot hold a thread for longer
REAP_PERIOD_S = 0.1          # how often connections past their read deadline are looked for
LINGER_S = 1.0               # after an error reply with the request unread: read and drop the
LINGER_BYTES = 1 << 20       # rest this long / this much, so that the client sees the reply
                             # instead of a reset (closing with unread input sends RST)
# Per client address, a token bucket. All course programs on this machine share one address
# (127.0.0.1): the course's load is ~800 req/s in all (8 subscribers at 10 ms), and the
# endpoint's capacity here is 3,400-5,100 req/s (bench/bench_shim_load.py, saturate). The
# default is above both, so neither the course nor the bench is ever limited; it caps what one
# address can take from the others when the endpoint is served beyond loopback or on a faster
# machine.
RATE_LIMIT = 10000.0         # default of `rate_limit`: requests/s per address (0: no limit)
RATE_BURST = 2000.0          # default of `rate_burst`: requests at once per address
MAX_RATE_CLIENTS = 4096      # addresses the limiter remembers at most


class RateLimiter:
    """A token bucket per client address: ``rate`` requests/s sustained, ``burst`` at once.

    Thread-safe. At most ``max_clients`` addresses are remembered: beyond that the ones whose
    bucket has refilled (owed nothing) are forgotten first.
    """

    def __init__(self, rate: float, burst: float, max_clients: int = MAX_RATE_CLIENTS) -> None:
        self.rate = max(0.0, float(rate))
        self.burst = max(1.0, float(burst))
        self._max = max(1, int(max_clients))
        self._buckets: dict[str, list[float]] = {}    # address -> [tokens, when]
        self._lock = threading.Lock()
        self.limited = 0

    def take(self, address: str, now: float | None = None) -> float:
        """0.0 if a request from ``address`` may go ahead now (it takes a token), else the
        seconds until it may."""
        if self.rate <= 0.0:
            return 0.0
        now = time.monotonic() if now is None else now
        with self._lock:
            bucket = self._buckets.get(address)
            if bucket is None:
                if len(self._buckets) >= self._max:
                    self._forget(now)
                bucket = self._buckets[address] = [self.burst, now]
            tokens = min(self.burst, bucket[0] + (now - bucket[1]) * self.rate)
            bucket[1] = now
            if tokens >= 1.0:
                bucket[0] = tokens - 1.0
                return 0.0
            bucket[0] = tokens
            self.limited += 1
            return (1.0 - tokens) / self.rate

    def _forget(self, now: float) -> None:
        full = [a for a, (tokens, when) in self._buckets.items()
                if tokens + (now - when) * self.rate >= self.burst]
        for a in full or list(self._buckets)[:max(1, self._max // 4)]:
            del self._buckets[a]
