"""The real-time mode of the rig's drivers and simulated devices: one daemon thread running a loop.

The devices are stepped explicitly by the co-simulation engine (reproducible runs); ``start()`` on a driver or
a twin runs the same step in a :class:`BackgroundLoop` instead, on the wall clock, until ``close()``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class BackgroundLoop:
    """A daemon thread that runs ``loop(halt)`` between :meth:`start` and :meth:`stop`.

    ``loop`` must return soon after the event ``halt`` is set: wait on it (see :func:`run_at_rate`) or check
    it at least once a period.
    """

    def __init__(self, name: str, loop: Callable[[threading.Event], None]) -> None:
        self.name = name
        self._loop = loop
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def at_rate(cls, name: str, tick: Callable[[], None], rate_hz: float) -> BackgroundLoop:
        """A loop that calls ``tick()`` every ``1 / rate_hz`` s (:func:`run_at_rate`)."""
        return cls(name, lambda halt: run_at_rate(tick, rate_hz, halt))

    @property
    def running(self) -> bool:
        """Whether the loop's thread is running."""
        return self._thread is not None

    def start(self) -> None:
        """Start the thread; nothing if it runs already."""
        if self._thread is not None:
            return
        self._halt.clear()
        self._thread = threading.Thread(target=self._loop, args=(self._halt,), name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Ask the loop to return and wait up to ``timeout_s`` for the thread; nothing if none runs."""
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None


def run_at_rate(tick: Callable[[], None], rate_hz: float, halt: threading.Event) -> None:
    """Call ``tick()`` every ``1 / rate_hz`` s of monotonic time until ``halt`` is set.

    The deadlines are absolute (start + k periods), so the rate does not drift by the tick's own duration; a
    late tick is followed by the next one at once until the schedule is caught up.
    """
    period = 1.0 / rate_hz
    next_tick = time.monotonic()
    while not halt.is_set():
        tick()
        next_tick += period
        halt.wait(max(0.0, next_tick - time.monotonic()))
