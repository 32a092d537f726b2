"""Pacing: the one difference between the two modes of the scheduler.

``AsFastAsPossible`` never waits. ``RealTime`` waits until the wall-clock deadline of each instant,
``start + t / rtf``, by sleeping until ``spin_ns`` before it and then spinning on ``perf_counter_ns``: the
OS sleep alone wakes up late by a scheduler quantum, the spin alone burns a core. It records the wake-up
lateness (wall time at wake minus deadline) of every instant. If the loop falls behind it does not skip:
it runs the late instants at once, and the lateness shows it.

On a shared or loaded machine the OS may hand the core to another process at the deadline: that lateness
is the OS scheduler's, not the pacer's. ``fifo_priority`` runs the loop under the Linux SCHED_FIFO policy
(as ``chrt -f`` would) for the duration of the run, where the process may (root or CAP_SYS_NICE); the
result says which policy was in force.
"""

from __future__ import annotations

import os
import time
from array import array

import numpy as np

from hil.engine.clock import NS_PER_S


class AsFastAsPossible:
    """No pacing: each instant runs as soon as the previous one is done."""

    realtime = False

    def start(self) -> None:
        """Nothing to set up: no instant is paced."""
        self._t0 = time.perf_counter_ns()

    def stop(self) -> None:
        """Nothing to restore."""

    @property
    def policy(self) -> str:
        """'none': no scheduling policy is set when nothing is paced."""
        return "none"

    def wait_until(self, t_ns: int, record: bool = True) -> int | None:
        """Return at once (no lateness: None)."""
        return None

    def deadline_wall_ns(self, t_ns: int) -> int | None:
        """None: no instant has a wall-clock deadline."""
        return None

    def lateness_us(self) -> dict[str, float] | None:
        """None: there is no wake-up lateness without pacing."""
        return None


class RealTime:
    """Paced by the wall clock at a real-time factor ``rtf`` (1.0 = real time, 0.5 = half speed)."""

    realtime = True

    def __init__(self, rtf: float = 1.0, spin_ns: int = 200_000, fifo_priority: int | None = None) -> None:
        if not (rtf > 0.0 and np.isfinite(rtf)):
            raise ValueError(f"rtf must be finite and > 0, got {rtf!r}")
        if spin_ns < 0:
            raise ValueError(f"spin_ns must be >= 0, got {spin_ns!r}")
        if fifo_priority is not None and not 1 <= fifo_priority <= 99:
            raise ValueError(f"fifo_priority must be in 1..99, got {fifo_priority!r}")
        self.rtf = float(rtf)
        self.spin_ns = int(spin_ns)
        self.fifo_priority = fifo_priority
        self._lateness = array("q")
        self._t0 = 0
        self._saved_policy: tuple[int, os.sched_param] | None = None
        self._policy = "SCHED_OTHER"

    @property
    def policy(self) -> str:
        """The scheduling policy the last run had: 'SCHED_FIFO <prio>' or 'SCHED_OTHER'."""
        return self._policy

    def start(self) -> None:
        """Start the run's wall clock, under SCHED_FIFO at ``fifo_priority`` where the OS permits it (else the
        default policy, named by :attr:`policy`)."""
        self._lateness = array("q")
        self._policy = "SCHED_OTHER"
        if self.fifo_priority is not None and hasattr(os, "sched_setscheduler"):
            saved = (os.sched_getscheduler(0), os.sched_getparam(0))
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.fifo_priority))
                self._saved_policy = saved
                self._policy = f"SCHED_FIFO {self.fifo_priority}"
            except PermissionError:
                pass  # not permitted here: run under the default policy, and say so in the result
        self._t0 = time.perf_counter_ns()

    def stop(self) -> None:
        """Restore the scheduling policy the process had before the run."""
        if self._saved_policy is not None:
            policy, param = self._saved_policy
            self._saved_policy = None
            os.sched_setscheduler(0, policy, param)

    def deadline_wall_ns(self, t_ns: int) -> int:
        """The perf_counter_ns time at which sim time t_ns is due."""
        return self._t0 + round(t_ns / self.rtf)

    def wait_until(self, t_ns: int, record: bool = True) -> int:
        """Sleep, then spin, until the deadline of t_ns; record and return the lateness of the wake-up
        (ns)."""
        deadline = self.deadline_wall_ns(t_ns)
        remaining = deadline - time.perf_counter_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) / NS_PER_S)
        now = time.perf_counter_ns()
        while now < deadline:
            now = time.perf_counter_ns()
        if record:
            self._lateness.append(now - deadline)
        return now - deadline

    def lateness_us(self) -> dict[str, float] | None:
        """Wake-up lateness p50, p99, max in microseconds over the instants of the run."""
        if not self._lateness:
            return None
        lat = np.frombuffer(self._lateness, dtype=np.int64) / 1e3
        return {
            "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)),
            "max": float(lat.max()),
        }
