"""Stream watchdogs on integer-ns time: a stream silent for more than N of its periods is a fault.

A stream (F/T records, camera frames, platform feedback, MAVLink heartbeats, vehicle/FMU steps) is given by
the time stamp of its latest sample, as the supervisor's input sees it (arrival time). ``latency_ns`` adds a
known transport delay for streams stamped at their source (a camera frame stamped at capture and delivered
50 ms later). Before its first sample a stream counts as fed at the time of :meth:`Watchdog.reset` (the start
of the run), so a stream that never starts faults after the same silence as one that stops.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hil.engine.clock import NS_PER_S


@dataclass(frozen=True)
class Silence:
    """A stream silent for longer than its timeout: how long (ns) and the timeout (ns)."""

    stream: str
    silent_ns: int
    timeout_ns: int


class Watchdog:
    """One stream: nominal ``period_ns``, a fault when silent for more than ``periods`` periods."""

    def __init__(self, name: str, period_ns: int, periods: float = 3.0, latency_ns: int = 0) -> None:
        if isinstance(period_ns, bool) or not isinstance(period_ns, int) or period_ns <= 0:
            raise ValueError(f"period_ns must be a positive integer, got {period_ns!r}")
        if not (math.isfinite(periods) and periods >= 1.0):
            raise ValueError(f"periods must be a finite number >= 1, got {periods!r}")
        if isinstance(latency_ns, bool) or not isinstance(latency_ns, int) or latency_ns < 0:
            raise ValueError(f"latency_ns must be an integer >= 0, got {latency_ns!r}")
        self.name = name
        self.period_ns = period_ns
        self.periods = float(periods)
        self.timeout_ns = round(periods * period_ns) + latency_ns
        self.last_ns = 0

    @classmethod
    def from_period_s(
        cls, name: str, period_s: float, periods: float = 3.0, latency_s: float = 0.0
    ) -> Watchdog:
        """A watchdog from a period and a latency in seconds (converted once, here)."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(
                f"period_s of stream {name!r} must be a positive finite number, got {period_s!r}"
            )
        if not (math.isfinite(latency_s) and latency_s >= 0):
            raise ValueError(f"latency_s of stream {name!r} must be a finite number >= 0, got {latency_s!r}")
        return cls(name, round(period_s * NS_PER_S), periods, round(latency_s * NS_PER_S))

    def reset(self, t0_ns: int = 0) -> None:
        """Arm the watchdog at ``t0_ns``: the start counts as a sample."""
        self.last_ns = int(t0_ns)

    def feed(self, stamp_ns: int | None) -> None:
        """Take the latest sample's stamp (None: no sample yet). Older stamps than the last are ignored."""
        if stamp_ns is not None:
            self.last_ns = max(self.last_ns, int(stamp_ns))

    def silent_ns(self, t_ns: int) -> int:
        """How long the stream has been silent at ``t_ns`` (ns since its last reading)."""
        return int(t_ns) - self.last_ns

    def expired(self, t_ns: int) -> bool:
        """True if the stream has been silent for more than its timeout at ``t_ns``."""
        return self.silent_ns(t_ns) > self.timeout_ns


class WatchdogBank:
    """The watchdogs of every stream of a run, fed together from a mapping stream -> latest stamp."""

    def __init__(self, watchdogs: Mapping[str, Watchdog] | None = None) -> None:
        self.watchdogs: dict[str, Watchdog] = dict(watchdogs or {})

    @classmethod
    def from_periods(
        cls,
        periods_s: Mapping[str, float],
        periods: float = 3.0,
        latencies_s: Mapping[str, float] | None = None,
    ) -> WatchdogBank:
        """One watchdog per stream name -> nominal period (s), with optional per-stream latencies (s)."""
        latencies = dict(latencies_s or {})
        unknown = set(latencies) - set(periods_s)
        if unknown:
            raise ValueError(f"latencies_s names streams without a period: {', '.join(sorted(unknown))}")
        return cls(
            {
                name: Watchdog.from_period_s(name, period, periods, latencies.get(name, 0.0))
                for name, period in periods_s.items()
            }
        )

    def reset(self, t0_ns: int = 0) -> None:
        """Restart every watchdog as if each stream had spoken at ``t0_ns``."""
        for watchdog in self.watchdogs.values():
            watchdog.reset(t0_ns)

    def check(self, t_ns: int, stamps: Mapping[str, int | None]) -> list[Silence]:
        """Feed the stamps given, then return every stream silent for too long at ``t_ns``.

        A stamp is integer ns (a Python or numpy integer) or None (no sample yet); anything else, or a
        name without a watchdog, raises ValueError. A stream not in ``stamps`` is not fed (it goes silent).
        """
        t_ns = int(t_ns)
        watchdogs = self.watchdogs
        for name, stamp in stamps.items():
            watchdog = watchdogs.get(name)
            if watchdog is None:
                raise ValueError(f"stream {name!r} has no watchdog (watched: {', '.join(watchdogs)})")
            if stamp is None:
                continue
            if type(stamp) is not int:
                stamp = _stamp_ns(name, stamp)
            if stamp > watchdog.last_ns:  # Watchdog.feed, inlined: run every tick
                watchdog.last_ns = stamp
        return [
            Silence(w.name, t_ns - w.last_ns, w.timeout_ns)
            for w in watchdogs.values()
            if t_ns - w.last_ns > w.timeout_ns
        ]


def _stamp_ns(name: str, stamp: object) -> int:
    """A numpy integer stamp as int; ValueError for anything else that is not an int (bool included)."""
    if isinstance(stamp, bool) or not isinstance(stamp, int | np.integer):
        raise ValueError(f"stream {name!r}: a stamp must be integer ns or None, got {stamp!r}")
    return int(stamp)
