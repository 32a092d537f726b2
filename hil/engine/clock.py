"""Simulation time on integer nanoseconds.

Tick k of a component with rate f happens at ``round(k * 1e9 / f)`` ns, computed exactly with rational
arithmetic from k (never by adding a period to the previous tick), so a 33 Hz component has exactly 1980
ticks in 60 s and its 1980th tick is at exactly 60 s. Rounding is half-up. A run of duration T covers the
half-open interval [0, T): the tick at exactly T belongs to the next run.
"""

from __future__ import annotations

import math
from fractions import Fraction

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """A duration in seconds as integer nanoseconds (nearest). Rejects NaN, inf and negative values."""
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f"seconds must be finite and >= 0, got {seconds!r}")
    return round(Fraction(seconds) * NS_PER_S)


def ns_to_seconds(t_ns: int) -> float:
    """Integer nanoseconds as float seconds (for output and for components that want seconds)."""
    return t_ns / NS_PER_S


class Rate:
    """A fixed tick rate and its exact tick times.

    The rate is held as a Fraction: a float such as 33.0 or 12.5 is taken exactly, so tick times never
    accumulate rounding. ``Rate(33).time_ns(k) == round(k * 1e9 / 33)``.
    """

    __slots__ = ("_add", "_den", "_hz", "_num")

    def __init__(self, hz: float | int | Fraction) -> None:
        if isinstance(hz, float) and not math.isfinite(hz):
            raise ValueError(f"rate_hz must be finite, got {hz!r}")
        value = Fraction(hz)
        if value <= 0:
            raise ValueError(f"rate_hz must be > 0, got {hz!r}")
        if value > NS_PER_S:
            raise ValueError(f"rate_hz must be <= 1e9 (one tick per ns at most), got {hz!r}")
        self._hz = value
        # floor(k * 1e9 * q / p + 1/2) = floor((2 k 1e9 q + p) / (2 p)) for f = p / q, all in integers;
        # the constants once here (a Fraction's numerator is a property: 0.7 us per tick time otherwise)
        p, q = value.numerator, value.denominator
        self._num, self._add, self._den = 2 * NS_PER_S * q, p, 2 * p

    @property
    def hz(self) -> float:
        """The rate in Hz (a float; the exact ratio is kept internally for the tick arithmetic)."""
        return float(self._hz)

    def time_ns(self, k: int) -> int:
        """The time of tick k in ns: round-half-up of k * 1e9 / f, exact."""
        return (k * self._num + self._add) // self._den

    def ticks_before(self, t_ns: int) -> int:
        """How many ticks happen in [0, t_ns): the smallest k with time_ns(k) >= t_ns."""
        if t_ns <= 0:
            return 0
        # floor((k num + add) / den) >= t  <=>  k num + add >= t den (t an integer)  <=>  k >= (t den - add)
        # / num: the ceiling of that, in integers
        return max(-((self._add - t_ns * self._den) // self._num), 0)

    def __repr__(self) -> str:
        return f"Rate({self.hz:g} Hz)"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Rate) and other._hz == self._hz

    def __hash__(self) -> int:
        return hash(self._hz)
