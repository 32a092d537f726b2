"""Per-component timing of a run: step durations, wake-up lateness, overruns; summarised per window.

The scheduler measures each step with two ``perf_counter_ns`` reads and appends the duration (and, in
real time, the wake-up lateness of the instant the component was stepped at) to this component's arrays of
the current window: plain ``array('q')`` appends on the hot path, no numpy per tick. Every ``period_ns`` of
sim time (1 s by default) the window is summarised (numpy percentiles over at most a window of samples,
once per window and component) and handed to the timing observers, e.g. the run log's ``/engine/timing``
channel; the run's totals (``totals()``) cover every step of the run.

Durations are wall-clock time and differ between runs of the same seed: they are the one part of a run log
that is not deterministic.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from hil.engine.clock import NS_PER_S


@dataclass(frozen=True)
class ComponentTiming:
    """One component over one window of sim time [start_ns, end_ns) (or over the whole run).

    ``count``: steps started in the window (periodic ticks, event triggers, offloaded starts);
    ``step_us``: median, p99 (numpy's linear percentile), max and mean of the step durations measured in the
    window (an offloaded step is measured where it runs - in its worker - and its duration
    falls in the window of its delivery; None when no duration was measured); ``lateness_us``: p50, p99,
    max of the wake-up lateness of the instants it was stepped at (real time only, else None);
    ``overruns``: its deadline misses in the window; ``skipped``: triggers dropped while an offloaded
    step was in flight.
    """

    component: str
    start_ns: int
    end_ns: int
    count: int
    step_us: dict[str, float] | None
    lateness_us: dict[str, float] | None
    overruns: int
    skipped: int

    def to_dict(self) -> dict[str, object]:
        """The figures as a JSON-serialisable dict."""
        return asdict(self)


TimingObserver = Callable[[int, Sequence[ComponentTiming]], None]


def _stats(samples_ns: array, keys: tuple[str, ...]) -> dict[str, float] | None:
    """(median or p50, p99, max[, mean]) of integer-ns samples, in microseconds; None for no samples.
    The mean is what a component costs a run (count x mean): a step that is cheap on most ticks and dear
    on some (a reference that changes only while a task runs) has a median far below it."""
    if not samples_ns:
        return None
    us = np.frombuffer(samples_ns, dtype=np.int64) / 1e3
    p50, p99 = np.percentile(us, (50, 99))
    stats = {keys[0]: float(p50), keys[1]: float(p99), keys[2]: float(us.max())}
    if len(keys) > 3:
        stats[keys[3]] = float(us.mean())
    return stats


_STEP_KEYS = ("median", "p99", "max", "mean")
_LATENESS_KEYS = ("p50", "p99", "max")


class TimingRecorder:
    """The timing of the components of one run, indexed as ``System.order()`` (the scheduler's lists).

    The scheduler appends to ``step_ns[i]`` / ``lateness_ns[i]`` itself (the hot path);
    ``window(end_ns, steps, overruns, skipped)`` closes the current window, given the run's running totals.
    """

    def __init__(self, names: Sequence[str], realtime: bool, period_ns: int = NS_PER_S) -> None:
        if isinstance(period_ns, bool) or not isinstance(period_ns, int) or period_ns <= 0:
            raise ValueError(f"period_ns must be an integer > 0, got {period_ns!r}")
        self.names = list(names)
        self.realtime = realtime
        self.period_ns = period_ns
        n = len(self.names)
        self.step_ns = [array("q") for _ in range(n)]
        self.lateness_ns = [array("q") for _ in range(n)]
        self._all_step = [array("q") for _ in range(n)]
        self._all_lateness = [array("q") for _ in range(n)]
        self._steps_before = [0] * n
        self._overruns_before = [0] * n
        self._skipped_before = [0] * n
        self.start_ns = 0
        self.next_window_ns = period_ns

    def window(
        self,
        end_ns: int,
        steps: Sequence[int],
        overruns: Sequence[int],
        skipped: Sequence[int],
        summarise: bool = True,
    ) -> list[ComponentTiming]:
        """Summarise [start, end_ns) for every component, then start the next window at end_ns.
        ``steps``/``overruns``/``skipped`` are the run's running totals (the window's share is the
        difference). ``summarise=False`` (nobody observes the windows) only moves the window's samples
        into the run's totals and returns [] (no percentiles)."""
        out = []
        for i, name in enumerate(self.names):
            durations, late = self.step_ns[i], self.lateness_ns[i]
            if summarise:
                out.append(
                    ComponentTiming(
                        component=name,
                        start_ns=self.start_ns,
                        end_ns=end_ns,
                        count=steps[i] - self._steps_before[i],
                        step_us=_stats(durations, _STEP_KEYS),
                        lateness_us=_stats(late, _LATENESS_KEYS) if self.realtime else None,
                        overruns=overruns[i] - self._overruns_before[i],
                        skipped=skipped[i] - self._skipped_before[i],
                    )
                )
            self._all_step[i].extend(durations)
            self._all_lateness[i].extend(late)
            self.step_ns[i], self.lateness_ns[i] = array("q"), array("q")
            self._steps_before[i] = steps[i]
            self._overruns_before[i], self._skipped_before[i] = overruns[i], skipped[i]
        self.start_ns = end_ns
        self.next_window_ns = end_ns + self.period_ns
        return out

    def totals(
        self, end_ns: int, steps: Sequence[int], overruns: Sequence[int], skipped: Sequence[int]
    ) -> list[ComponentTiming]:
        """Every component over the whole run [0, end_ns) (call after the last window was closed)."""
        return [
            ComponentTiming(
                component=name,
                start_ns=0,
                end_ns=end_ns,
                count=steps[i],
                step_us=_stats(self._all_step[i], _STEP_KEYS),
                lateness_us=_stats(self._all_lateness[i], _LATENESS_KEYS) if self.realtime else None,
                overruns=overruns[i],
                skipped=skipped[i],
            )
            for i, name in enumerate(self.names)
        ]
