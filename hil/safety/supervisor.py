"""SafetySupervisor: checks every input and output of an arm tick, latches the safe stop on the first fault.

Each arm tick the supervisor is given a mapping of named signals (any subset of :data:`SIGNALS`) and the
latest sample stamp of each watched stream. Every numeric value is checked for NaN/inf, then against its
limit (hil.safety.limits.SafetyLimits); every stream against its watchdog (hil.safety.watchdog). The first
fault latches the safe stop, at the tick that saw it:

- ``stop_arm``: the arm stops (servo stop: hold the measured joint positions at the stop, zero speed);
- ``hold_platform``: the platform keeps its last commanded pose (no new setpoints);
- ``hold_vehicle``: the vehicle holds station at its pose at the stop (its setpoint frozen there).

:class:`SafeStopHold` applies these to the commands. Each fault is recorded once per episode (when its
check goes from ok to fault) as a :class:`SafetyEvent`; with ``continue_on_fault`` the events are recorded
and nothing stops. :class:`SafetySupervisorComponent` is the supervisor as an engine component.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hil.engine.clock import NS_PER_S
from hil.engine.component import Component
from hil.frames import Pose
from hil.getters import tuple_getter
from hil.safety.limits import SafetyLimits, stream_periods
from hil.safety.watchdog import WatchdogBank
from rig.stewart.geometry import DEFAULT_GEOMETRY, StewartGeometry, workspace_violations

if TYPE_CHECKING:
    from hil.scenario.models import Scenario

Vec = NDArray[np.float64]

#: The signals the supervisor knows, with what is checked (units as in docs/architecture.md).
SIGNALS: dict[str, str] = {
    "wrench": "interaction wrench [f; tau] at the contact (bias and tool weight removed): |f|, |tau|",
    "wrench_ft": "raw F/T reading (sensor frame): finite",
    "q": "measured joint positions: q_min <= q <= q_max",
    "qd": "measured joint speeds: |qd| <= qd_max",
    "tau": "measured joint torques: |tau| <= tau_max",
    "q_cmd": "commanded joint positions: q_min <= q <= q_max",
    "qd_cmd": "commanded joint speeds: |qd| <= qd_max",
    "tcp_speed": "TCP linear speed, m/s (a number, or a twist/velocity whose first 3 entries are linear)",
    "base_motion": "estimated base motion p_v: finite",
    "platform_pose": "platform pose in the platform base frame (Pose): workspace box and leg stroke",
    "platform_legs": "measured leg lengths: stroke",
    "platform_legs_cmd": "commanded leg lengths: stroke, and |cmd - measured| <= leg_tracking_m",
    "vehicle_position": "vehicle position in world: |p - start| <= radius + margin",
    "controller_fault": "the arm controller's fault string (None: healthy)",
    "fmu_error": "the vehicle model's step error (None: healthy)",
    "vehicle_fault": "the vehicle's own fault report, e.g. its MAVLink link watchdog (None: healthy)",
}
#: A value within this relative distance of its limit counts as at the limit: a command clipped to a limit
#: (pi rad/s) may come out of its arithmetic 1 ulp beyond it.
LIMIT_RTOL = 1e-9
STOP_ACTION = "safe stop: arm servo stop, platform holds, vehicle holds station"
CONTINUE_ACTION = "continue (continue_on_fault)"
STOPPED_ACTION = "recorded (already stopped)"


@dataclass(frozen=True)
class SafetyEvent:
    """One fault: when (sim ns), what (the check, e.g. "force", "q[2]", "stream.ft", "nonfinite.wrench[0]"),
    the value and the limit it crossed (SI units of the signal; seconds for a stream's silence; NaN where
    there is no number), what the supervisor did, and a detail text (an error message)."""

    t_ns: int
    what: str
    value: float
    limit: float
    action: str
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: NaN/inf become None."""

        def number(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "t_s": self.t_ns / NS_PER_S,
            "what": self.what,
            "value": number(self.value),
            "limit": number(self.limit),
            "action": self.action,
            "detail": self.detail,
        }

    def text(self) -> str:
        """One line for the log's /events channel and the run summary."""
        detail = f" ({self.detail})" if self.detail else ""
        return (
            f"safety: {self.what} = {self.value:.6g}, limit {self.limit:.6g}{detail} "
            f"at t = {self.t_ns / NS_PER_S:.3f} s -> {self.action}"
        )


@dataclass(frozen=True)
class SafetyOutput:
    """The supervisor's verdict of one tick: the stop flags (latched) and the events recorded this tick."""

    stop_arm: bool
    hold_platform: bool
    hold_vehicle: bool
    events: tuple[SafetyEvent, ...] = ()
    stop_reason: str | None = None


@dataclass(frozen=True)
class _Violation:
    what: str
    value: float
    limit: float
    detail: str = ""


#: The signals that are faults reported by other components (a string, None: healthy).
_REPORTED = frozenset({"controller_fault", "fmu_error", "vehicle_fault"})
_NO_VIOLATIONS: tuple[_Violation, ...] = ()
_FLOAT64 = np.dtype(np.float64)
_FLOAT_MAX = float(np.finfo(np.float64).max)


def _vector(name: str, value: Any) -> Vec:
    out = np.asarray(value, dtype=float)
    if out.ndim > 1:
        raise ValueError(f"signal {name!r} must be a number or a 1-D array, got shape {out.shape}")
    return np.atleast_1d(out)


def _floats(name: str, value: Any) -> list[float]:
    """A signal's numbers as Python floats, converted once here: the checks compare floats (numpy's per-call
    cost on a 6-vector, microseconds, was most of a tick's cost). Same values as :func:`_vector`."""
    if type(value) is float:
        return [value]
    if type(value) is np.ndarray and value.dtype == _FLOAT64 and value.ndim == 1:
        return value.tolist()
    return _vector(name, value).tolist()


def _pose_floats(pose: Pose) -> list[float]:
    """Position then rotation (row-major) of a platform pose, as floats."""
    p, r = pose.position, pose.rotation
    if type(p) is np.ndarray and type(r) is np.ndarray:
        return p.tolist() + r.ravel().tolist()
    return np.concatenate([p, np.ravel(r)]).tolist()


def _norm(x: list[float]) -> float:
    """Euclidean norm, summed in order as np.linalg.norm's dot product does (the same float, tested)."""
    s = 0.0
    for v in x:
        s += v * v
    return math.sqrt(s)


def _nonfinite(name: str, x: list[float]) -> list[_Violation]:
    if math.isfinite(sum(x)):  # the common case: a sum is finite only if every term is
        return []
    return [
        _Violation(f"nonfinite.{name}[{i}]", v, math.nan) for i, v in enumerate(x) if not math.isfinite(v)
    ]


def _sized(name: str, x: list[float], n: int) -> list[float]:
    if len(x) != n:
        raise ValueError(f"signal {name!r} must have {n} entries, got {len(x)}")
    return x


class _Bounds:
    """lo <= x <= hi entry by entry, a value within LIMIT_RTOL of its limit counting as at the limit; the
    thresholds are computed once, as floats."""

    def __init__(self, lo: Iterable[float], hi: Iterable[float]) -> None:
        self.lo, self.hi = tuple(map(float, lo)), tuple(map(float, hi))
        self.n = len(self.lo)
        self._lo_ok = tuple(v - LIMIT_RTOL * abs(v) for v in self.lo)
        self._hi_ok = tuple(v + LIMIT_RTOL * abs(v) for v in self.hi)
        self.ok_range = (self._lo_ok, self._hi_ok)

    def clear(self, x: list[float]) -> bool:
        """True if no entry of (finite) x is beyond its bound."""
        return all(map(operator.le, self._lo_ok, x)) and all(map(operator.le, x, self._hi_ok))

    def violations(self, name: str, x: list[float]) -> Sequence[_Violation]:
        _sized(name, x, self.n)
        if self.clear(x):
            return _NO_VIOLATIONS
        out = []
        for i, (v, lo_ok, hi_ok) in enumerate(zip(x, self._lo_ok, self._hi_ok, strict=True)):
            if v < lo_ok:
                out.append(_Violation(f"{name}[{i}]", v, self.lo[i]))
            elif v > hi_ok:
                out.append(_Violation(f"{name}[{i}]", v, self.hi[i]))
        return out


class _Magnitudes:
    """|x| <= limit entry by entry, within LIMIT_RTOL of the limit; thresholds computed once, as floats."""

    def __init__(self, limit: Iterable[float]) -> None:
        self.limit = tuple(map(float, limit))
        self.n = len(self.limit)
        self._ok = tuple(v * (1.0 + LIMIT_RTOL) for v in self.limit)
        self.ok_range = (tuple(-v for v in self._ok), self._ok)  # |x| <= ok, as -ok <= x <= ok

    def clear(self, x: Iterable[float]) -> bool:
        """True if no entry of (finite) x is beyond its limit."""
        return all(map(operator.le, map(abs, x), self._ok))

    def violations(self, name: str, x: list[float]) -> Sequence[_Violation]:
        _sized(name, x, self.n)
        if self.clear(x):
            return _NO_VIOLATIONS
        return [
            _Violation(f"{name}[{i}]", v, self.limit[i])
            for i, (v, ok) in enumerate(zip(x, self._ok, strict=True))
            if abs(v) > ok
        ]


#: The signals that change at the platform's and the vehicle's rate, a quarter of the arm ticks: the
#: screen keeps the bytes of the last values it found clear, and redoes their own checks (leg tracking,
#: the platform's workspace, the vehicle's excursion) only for new values.
_SLOW = ("platform_legs", "platform_legs_cmd", "platform_pose", "vehicle_position")


class _Screen:
    """The all-clear test of one layout of a tick's signals (their names in order, each value's kind and
    shape), made from the supervisor's limits. It only says "nothing to report": a tick it does not clear (a
    value out of range, a reported fault, a layout it was not made for) is checked signal by signal
    (SafetySupervisor._signal_violations), which says what, and in which order.

    :meth:`load` puts the tick's numeric arrays and the platform pose into one float64 buffer, their bytes
    joined and copied in once (a tick whose arrays are not all native float64, 1-D, contiguous and of the
    layout's lengths is not loaded: the per-signal checks convert or refuse its values): the same floats
    as the per-signal checks see. The buffer is [lo | values | hi]; the values are the fast norm-checked
    signals (wrench, tcp speed), the other signals changing every tick, then the slow ones (:data:`_SLOW`:
    legs, platform pose as position and row-major rotation, vehicle position). :meth:`in_range` compares
    every value with its ok range, lo <= x and x <= hi, in one numpy comparison of the buffer's first two
    thirds with its last two (a float64 comparison is the Python float one); a norm-checked value's range
    is +-DBL_MAX (finite; its norm is checked after). :meth:`fast_norm_checked` and :meth:`slow` give the
    values the supervisor checks further, as floats, at the offsets ``*_at`` (None: not in the layout)."""

    def __init__(self, supervisor: SafetySupervisor, signals: Mapping[str, Any]) -> None:
        """ValueError if the layout cannot be screened (the per-signal check then handles its ticks)."""
        nones: list[str] = []  # None, or a reported fault (not screened: a fault is to be reported)
        floats: list[str] = []  # Python floats
        pose = False
        arrays: list[str] = []
        sizes: dict[str, int] = {}
        for name, value in signals.items():
            if name not in SIGNALS:
                raise ValueError(name)
            if value is None or name in _REPORTED:
                nones.append(name)
            elif name == "platform_pose":
                if not isinstance(value, Pose):
                    raise ValueError(name)
                pose = True
                sizes[name] = 12  # position, then the rotation row-major
            elif type(value) is float and name == "tcp_speed":
                floats.append(name)
                sizes[name] = 1
            elif type(value) is np.ndarray and value.dtype == _FLOAT64 and value.ndim == 1:
                arrays.append(name)
                sizes[name] = value.shape[0]
            else:
                raise ValueError(name)
        if sizes.get("wrench", 6) != 6 or sizes.get("vehicle_position", 3) != 3:
            raise ValueError("wrench or vehicle_position")
        if sizes.get("tcp_speed", 1) in (0, 2):  # a speed, or a velocity whose first 3 entries are linear
            raise ValueError("tcp_speed")
        tracked = "platform_legs" in sizes and "platform_legs_cmd" in sizes
        if tracked and (sizes["platform_legs"] != 6 or sizes["platform_legs_cmd"] != 6):
            raise ValueError("platform_legs")
        fast_normed = [n for n in ("wrench", "tcp_speed") if n in arrays]
        slow = [n for n in _SLOW if n in arrays or (n == "platform_pose" and pose)]
        order = fast_normed + [n for n in arrays if n not in fast_normed and n not in slow] + slow
        self.nones, self.floats, self.pose = tuple(nones), tuple(floats), pose
        loaded = [n for n in order if n != "platform_pose"]  # the pose's two arrays are loaded last
        self._arrays_of, self._floats_of = tuple_getter(loaded), tuple_getter(self.floats)
        self.lengths = [sizes[n] for n in loaded] + ([3, 9] if pose else [])
        offsets: dict[str, int] = {}
        lo: list[float] = []
        hi: list[float] = []
        for name in [*loaded, *(["platform_pose"] if pose else [])]:
            offsets[name] = len(lo)
            n = sizes[name]
            limit = supervisor._entry_limits.get(name)
            if limit is None:  # finiteness only (the norm-checked: their norms are checked after)
                ok_lo, ok_hi = (-_FLOAT_MAX,) * n, (_FLOAT_MAX,) * n
            elif limit.n == n:
                ok_lo, ok_hi = limit.ok_range
            else:
                raise ValueError(name)
            lo += ok_lo
            hi += ok_hi
        n = len(lo)
        self.buffer = np.concatenate([lo, np.zeros(n), hi])
        self._values = self.buffer[n : 2 * n]
        self._value_bytes = memoryview(self._values).cast("B")  # what load writes: the values' bytes
        # [lo | values] <= [values | hi] entry by entry: lo <= x, then x <= hi, in one comparison
        self._lower, self._upper = self.buffer[: 2 * n], self.buffer[n:]
        self._within = np.empty(2 * n, dtype=bool)
        self._all_within = np.ones(2 * n, dtype=bool).tobytes()
        n_fast = sum(sizes[name] for name in fast_normed)
        self._fast_normed = self._values[:n_fast]
        for name in self.floats:  # a float tcp speed: after the fast norm-checked arrays
            offsets[name] = n_fast
        first_slow = min((offsets[name] for name in slow), default=n)  # (the pose is loaded last)
        self._slow = self._values[first_slow:]
        self.wrench_at, self.tcp_at = offsets.get("wrench"), offsets.get("tcp_speed")
        self.tcp_size = sizes.get("tcp_speed", 0)
        slow_at = {name: offsets[name] - first_slow for name in slow}
        self.legs_at = (slow_at["platform_legs"], slow_at["platform_legs_cmd"]) if tracked else None
        self.vehicle_at = slow_at.get("vehicle_position")
        self.pose_at = slow_at.get("platform_pose")
        self.has_slow = bool(slow)
        # the bytes of the last slow values found clear (SafetySupervisor._slow_clear)
        self.slow_clear_key = b""

    def load(self, signals: Mapping[str, Any]) -> bool:
        """Put the tick's arrays into the buffer; False if this tick is not of this layout (a value of
        another length or kind, which the per-signal checks convert or refuse)."""
        arrays = self._arrays_of(signals)
        try:
            if self.pose:
                pose = signals["platform_pose"]
                if type(pose) is not Pose:
                    return False
                arrays += (pose.position, pose.rotation.reshape(9))
            if list(map(len, arrays)) != self.lengths:
                return False
            for a in arrays:  # native float64 (in practice numpy's own dtype object), 1-D: bytes = floats
                if (a.dtype is not _FLOAT64 and a.dtype != _FLOAT64) or a.ndim != 1:
                    return False
            # b"".join takes only contiguous buffers (TypeError); the slice, only the layout's size
            self._value_bytes[:] = b"".join(arrays)
        except (AttributeError, TypeError, ValueError):  # a number, a 0-D array, strings, objects
            return False
        if self.floats:
            return all(type(v) is float for v in self._floats_of(signals))
        return True

    def reports_fault(self, signals: Mapping[str, Any]) -> bool:
        """True if a reported-fault signal (or one None at the layout's first tick) holds a value."""
        for name in self.nones:
            if signals[name] is not None:
                return True
        return False

    def in_range(self) -> bool:
        """True if every loaded value is within its ok range (NaN and inf are not)."""
        np.less_equal(self._lower, self._upper, out=self._within)
        return self._within.tobytes() == self._all_within  # (a bytes compare: cheaper than count_nonzero)

    def fast_norm_checked(self, signals: Mapping[str, Any]) -> list[float]:
        """The wrench and the tcp speed (an array, or the float signal) as floats."""
        x = self._fast_normed.tolist()
        if self.floats:
            x += self._floats_of(signals)
        return x

    def slow_key(self) -> bytes:
        """The slow signals' values, bit for bit (b"" if the layout has none)."""
        return self._slow.tobytes()

    def slow(self) -> list[float]:
        """The slow signals' values as floats, at ``legs_at``, ``pose_at``, ``vehicle_at``."""
        return self._slow.tolist()


class SafetySupervisor:
    """Checks a tick's signals and streams against ``limits``; latches the safe stop on the first fault.

    ``streams``: the watched streams, name -> nominal period (s) (hil.safety.limits.stream_periods gives the
    run's), with optional ``latencies_s`` for streams stamped at their source. ``geometry``: the platform
    whose workspace and stroke are checked. ``vehicle_start``/``vehicle_radius_m``: the safety sphere
    (radius from the limits, or this one if the limits leave it None); without a start the first vehicle
    position seen is taken as the centre.
    """

    def __init__(
        self,
        limits: SafetyLimits | None = None,
        *,
        continue_on_fault: bool = False,
        streams: Mapping[str, float] | None = None,
        latencies_s: Mapping[str, float] | None = None,
        geometry: StewartGeometry = DEFAULT_GEOMETRY,
        vehicle_start: Vec | None = None,
        vehicle_radius_m: float | None = None,
    ) -> None:
        self.limits = limits or SafetyLimits()
        self.continue_on_fault = bool(continue_on_fault)
        self.watchdogs = WatchdogBank.from_periods(streams or {}, self.limits.watchdog_periods, latencies_s)
        self.geometry = geometry
        radius = (
            self.limits.vehicle_radius_m if self.limits.vehicle_radius_m is not None else vehicle_radius_m
        )
        if radius is not None and not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"vehicle_radius_m must be a positive finite number, got {radius!r}")
        self.vehicle_radius_m = radius
        self._vehicle_start = (
            None
            if vehicle_start is None
            else _sized("vehicle_start", _vector("vehicle_start", vehicle_start).tolist(), 3)
        )
        lim = self.limits
        tol = lim.platform_tolerance
        legs = _Bounds([geometry.leg_min - tol] * 6, [geometry.leg_max + tol] * 6)
        joint_positions, joint_speeds = _Bounds(lim.q_min, lim.q_max), _Magnitudes(lim.qd_max)
        tau = _Magnitudes(lim.tau_max)
        #: the limit check of each numeric signal (a signal not here is checked for NaN/inf only)
        self._limit_checks: dict[str, Callable[[str, list[float]], Sequence[_Violation]]] = {
            "wrench": self._wrench,
            "q": joint_positions.violations,
            "q_cmd": joint_positions.violations,
            "qd": joint_speeds.violations,
            "qd_cmd": joint_speeds.violations,
            "tau": tau.violations,
            "tcp_speed": self._tcp_speed,
            "platform_legs": legs.violations,
            "platform_legs_cmd": legs.violations,
            "vehicle_position": self._vehicle_excursion,
        }
        #: the per-entry limit of each signal (the screen's ok ranges)
        self._entry_limits: dict[str, _Bounds | _Magnitudes] = {
            "q": joint_positions,
            "q_cmd": joint_positions,
            "qd": joint_speeds,
            "qd_cmd": joint_speeds,
            "tau": tau,
            "platform_legs": legs,
            "platform_legs_cmd": legs,
        }
        self._leg_tracking = _Magnitudes([lim.leg_tracking_m] * 6)
        self._vehicle_allowed = (
            None if self.vehicle_radius_m is None else self.vehicle_radius_m + lim.vehicle_margin_m
        )
        self.reset()

    @property
    def streams(self) -> tuple[str, ...]:
        """The names of the watched streams."""
        return tuple(self.watchdogs.watchdogs)

    def reset(self, t0_ns: int = 0) -> None:
        """Clear the latch and the events; arm the watchdogs at ``t0_ns``."""
        self.events: list[SafetyEvent] = []
        self.stop_event: SafetyEvent | None = None
        self._active: set[str] = set()
        self._center = None if self._vehicle_start is None else list(self._vehicle_start)
        # the memo of the platform's workspace check (_platform): the last pose checked and its verdict
        self._platform_key: tuple[Any, ...] | None = None
        self._platform_verdict: list[_Violation] = []
        self._screens: dict[tuple[str, ...], _Screen] = {}  # by layout; their memos assume this centre
        self._quiet = SafetyOutput(False, False, False)
        self.watchdogs.reset(t0_ns)

    @property
    def stopped(self) -> bool:
        """True once the safe stop is latched (never with continue_on_fault)."""
        return self.stop_event is not None

    # --- the checks ---
    @staticmethod
    def _tcp_speed_of(x: list[float]) -> float:
        """A speed, or the norm of a velocity's first three (linear) entries."""
        return abs(x[0]) if len(x) == 1 else _norm(x[:3])

    def _excursion(self, p: list[float]) -> float:
        """|p - centre| (a norm as :func:`_norm`: the same sum, written out for the 3-vector)."""
        (x, y, z), (cx, cy, cz) = p, self._center
        dx, dy, dz = x - cx, y - cy, z - cz
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def _wrench(self, name: str, w: list[float]) -> Sequence[_Violation]:
        _sized(name, w, 6)
        lim = self.limits
        out = []
        if (f := _norm(w[:3])) > lim.force_n:
            out.append(_Violation("force", f, lim.force_n))
        if (m := _norm(w[3:])) > lim.torque_nm:
            out.append(_Violation("torque", m, lim.torque_nm))
        return out

    def _tcp_speed(self, name: str, x: list[float]) -> Sequence[_Violation]:
        if (speed := self._tcp_speed_of(x)) > self.limits.tcp_speed_mps:
            return [_Violation("tcp_speed", speed, self.limits.tcp_speed_mps)]
        return _NO_VIOLATIONS

    def _vehicle_excursion(self, name: str, p: list[float]) -> Sequence[_Violation]:
        _sized(name, p, 3)
        if self._center is None:
            self._center = list(p)
        allowed = self._vehicle_allowed
        if allowed is not None and (d := self._excursion(p)) > allowed:
            return [_Violation("vehicle_excursion", d, allowed)]
        return _NO_VIOLATIONS

    @staticmethod
    def _pose_key(pose: Pose) -> tuple[Any, ...] | None:
        """The pose's value, bit for bit (None: not arrays, not memoised)."""
        p, r = pose.position, pose.rotation
        if type(p) is np.ndarray and type(r) is np.ndarray:
            return (p.dtype, p.shape, p.tobytes(), r.dtype, r.shape, r.tobytes())
        return None

    def _platform(self, pose: Pose) -> list[_Violation]:
        """The platform geometry's workspace box and leg stroke of a finite pose (rig.stewart.geometry, the
        one place of that check). The platform pose changes at the platform's rate, a quarter of the ticks:
        the check is redone only for a new value, else its verdict is the last one's."""
        key = self._pose_key(pose)
        if key is None or key != self._platform_key:
            out = []
            for v in workspace_violations(self.geometry, pose, self.limits.platform_tolerance):
                bound = v.lower if v.value < v.lower else v.upper
                out.append(_Violation(f"platform.{v.name}", v.value, bound))
            self._platform_key, self._platform_verdict = key, out
        return self._platform_verdict

    def _screened(self, signals: Mapping[str, Any]) -> _Screen | None:
        """The screen of this tick's layout, loaded with the tick's values; None if the layout cannot be
        screened. A screen is made at the first tick of a layout (its names in order), and again if the
        kinds or shapes of the values under the same names changed."""
        key = tuple(signals)
        screen = self._screens.get(key)
        if screen is not None and screen.load(signals):
            return screen
        if len(self._screens) >= 64:  # layouts that keep changing: start over rather than grow
            self._screens.clear()
        try:
            screen = self._screens[key] = _Screen(self, signals)
        except ValueError:
            return None
        return screen if screen.load(signals) else None

    def _all_clear(self, signals: Mapping[str, Any]) -> bool:
        """True if no signal has anything to report (the usual tick), from one pass over the values; False
        says only that the signals are to be checked one by one. Each check here is the per-signal check's
        own comparison on the same floats, so "clear" is exactly "no violation" (tests/hil/safety)."""
        screen = self._screened(signals)
        if screen is None or (screen.nones and screen.reports_fault(signals)) or not screen.in_range():
            return False  # a reported fault; NaN, inf or an entry beyond its limit
        lim = self.limits
        x = screen.fast_norm_checked(signals)
        if (i := screen.wrench_at) is not None:  # interaction force and torque (_wrench: _norm's sums)
            f0, f1, f2, m0, m1, m2 = x[i : i + 6]
            if not (
                math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) <= lim.force_n
                and math.sqrt(m0 * m0 + m1 * m1 + m2 * m2) <= lim.torque_nm
            ):
                return False
        if (i := screen.tcp_at) is not None:  # tcp speed (_tcp_speed: a number, or a velocity's linear part)
            if screen.tcp_size == 1:
                speed = abs(x[i])
            else:
                v0, v1, v2 = x[i : i + 3]
                speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if not speed <= lim.tcp_speed_mps:
                return False
        return not screen.has_slow or self._slow_clear(screen, signals)

    def _slow_clear(self, screen: _Screen, signals: Mapping[str, Any]) -> bool:
        """The checks of the slow signals (finite, within their ranges): leg tracking, the platform's
        workspace, the vehicle's excursion; each a function of their floats only, so values already found
        clear (the same bytes) are clear again."""
        key = screen.slow_key()
        if key == screen.slow_clear_key:
            return True
        x = screen.slow()
        if screen.legs_at is not None:  # leg tracking: |commanded - measured| (_signal_violations)
            i, j = screen.legs_at
            if not self._leg_tracking.clear(map(operator.sub, x[j : j + 6], x[i : i + 6])):
                return False
        if (i := screen.vehicle_at) is not None:  # vehicle excursion (_vehicle_excursion)
            if self._center is None:  # the first position seen is the centre: set by the full check
                return False
            allowed = self._vehicle_allowed
            if allowed is not None and not self._excursion(x[i : i + 3]) <= allowed:
                return False
        if screen.pose_at is not None and self._platform(signals["platform_pose"]):  # workspace, stroke
            return False
        screen.slow_clear_key = key
        return True

    def _signal_violations(self, signals: Mapping[str, Any]) -> list[_Violation]:
        """Every signal checked one by one, in the order of the events: NaN/inf first (a non-finite value has
        no meaningful comparison, its finiteness fault says it all), the platform's workspace, the limits,
        the faults reported by other components."""
        if not signals.keys() <= SIGNALS.keys():
            unknown = next(name for name in signals if name not in SIGNALS)
            raise ValueError(f"unknown safety signal {unknown!r}; known: {', '.join(SIGNALS)}")
        nonfinite: list[_Violation] = []
        platform: list[_Violation] = []
        limits: list[_Violation] = []
        reported: list[_Violation] = []
        legs = legs_cmd = None
        checks = self._limit_checks
        for name, value in signals.items():
            if value is None:
                continue
            if name in _REPORTED:
                reported.append(_Violation(name, math.nan, math.nan, str(value)))
                continue
            if name == "platform_pose":
                if not isinstance(value, Pose):
                    raise ValueError(
                        f"signal 'platform_pose' must be a hil.frames.Pose, got {type(value).__name__}"
                    )
                x = _pose_floats(value)
            else:
                x = _floats(name, value)
            if bad := _nonfinite(name, x):
                nonfinite.extend(bad)
                continue
            if name == "platform_pose":
                platform = self._platform(value)
                continue
            check = checks.get(name)
            if check is not None:
                limits.extend(check(name, x))
            if name == "platform_legs":
                legs = x
            elif name == "platform_legs_cmd":
                legs_cmd = x
        if legs is not None and legs_cmd is not None:
            error = [c - m for c, m in zip(legs_cmd, legs, strict=True)]
            limits.extend(self._leg_tracking.violations("leg_tracking", error))
        return nonfinite + platform + limits + reported

    def _stream_violations(self, t_ns: int, stamps: Mapping[str, int | None]) -> list[_Violation]:
        """Every watched stream silent for too long (its stamps fed first)."""
        silences = self.watchdogs.check(t_ns, stamps)
        if not silences:
            return []
        return [
            _Violation(f"stream.{s.stream}", s.silent_ns / NS_PER_S, s.timeout_ns / NS_PER_S)
            for s in silences
        ]

    def check(
        self, t_ns: int, signals: Mapping[str, Any], stamps: Mapping[str, int | None] | None = None
    ) -> SafetyOutput:
        """Check one tick at ``t_ns``: ``signals`` (names of :data:`SIGNALS`; None values are skipped) and
        ``stamps`` (stream -> latest sample time in ns, None before the first). Returns the stop flags, which
        are set from this very tick when it sees the first fault, and the events recorded this tick."""
        t_ns = int(t_ns)
        violations = [] if self._all_clear(signals) else self._signal_violations(signals)
        streams = self._stream_violations(t_ns, stamps or {})
        if streams:
            violations += streams
        elif not violations and not self._active:  # a quiet tick: nothing new, the flags as they were
            return self._quiet
        now_active = {v.what for v in violations}
        new: list[SafetyEvent] = []
        for v in violations:
            if v.what in self._active or any(e.what == v.what for e in new):
                continue
            if self.stop_event is not None:
                action = STOPPED_ACTION
            elif self.continue_on_fault:
                action = CONTINUE_ACTION
            else:
                action = STOP_ACTION
            event = SafetyEvent(t_ns, v.what, v.value, v.limit, action, v.detail)
            if action == STOP_ACTION:
                self.stop_event = event
                self._quiet = SafetyOutput(True, True, True, (), event.what)
            new.append(event)
        self._active = now_active
        self.events.extend(new)
        if not new:
            return self._quiet
        stop = self.stopped
        return SafetyOutput(
            stop, stop, stop, tuple(new), None if self.stop_event is None else self.stop_event.what
        )

    def summary(self) -> dict[str, Any]:
        """For the run's metrics: ``safety_stop`` (what stopped it, or None), its time, and every event."""
        return {
            "safety_stop": None if self.stop_event is None else self.stop_event.what,
            "safety_stop_t_s": None if self.stop_event is None else self.stop_event.t_ns / NS_PER_S,
            "events": [e.to_dict() for e in self.events],
        }


def supervisor_for_scenario(
    scenario: Scenario,
    *,
    streams: Iterable[str] = ("ft", "camera", "platform", "fmu"),
    geometry: StewartGeometry = DEFAULT_GEOMETRY,
    vehicle_start: Vec | None = None,
    camera_stamped_at_capture: bool = True,
) -> SafetySupervisor:
    """The supervisor of a scenario: its ``[safety]`` limits and continue_on_fault, the watched ``streams``
    (of ft, camera, platform, fmu, mavlink) at the scenario's rates, the camera's latency added to its
    timeout if its stamps are capture times, the safety sphere of radius optimise.radius_m (unless the
    limits set one) around ``vehicle_start``."""
    limits = scenario.safety.limits
    t = scenario.timing
    periods = stream_periods(limits, t.arm_hz, t.vehicle_hz, t.camera_hz)
    names = list(streams)
    unknown = [n for n in names if n not in periods]
    if unknown:
        raise ValueError(f"streams: unknown {unknown}; known: {', '.join(periods)}")
    latencies = {"camera": t.camera_latency_s} if "camera" in names and camera_stamped_at_capture else {}
    return SafetySupervisor(
        limits,
        continue_on_fault=scenario.safety.continue_on_fault,
        streams={n: periods[n] for n in names},
        latencies_s=latencies,
        geometry=geometry,
        vehicle_start=vehicle_start,
        vehicle_radius_m=scenario.optimise.radius_m,
    )


@dataclass
class SafeStopHold:
    """Applies the safe stop to the commands: what the arm, platform and vehicle are sent once stopped.

    The held values are those at the first stopped tick: the measured joint positions (servo stop: hold
    there, zero speed), the last platform setpoint sent before the stop, the vehicle pose at the stop.
    """

    _q: Vec | None = field(default=None, repr=False)
    _platform: Any = field(default=None, repr=False)
    _platform_seen: Any = field(default=None, repr=False)
    _vehicle: Pose | None = field(default=None, repr=False)

    def reset(self) -> None:
        """Forget the held poses and configuration (a new run)."""
        self._q = self._platform = self._platform_seen = self._vehicle = None

    def arm(self, stop: bool, q_meas: Vec, q_cmd: Vec, qd_cmd: Vec) -> tuple[Vec, Vec]:
        """(q, qd) to servo: the command while running; the measured q at the stop and zero speed after."""
        if not stop:
            return q_cmd, qd_cmd
        if self._q is None:
            self._q = np.array(q_meas, dtype=float)
        return self._q.copy(), np.zeros_like(self._q)

    def platform(self, hold: bool, setpoint: Any) -> Any:
        """The platform setpoint to send: the new one while running, the last one sent before the stop."""
        if not hold:
            self._platform_seen = setpoint
            return setpoint
        if self._platform is None:
            self._platform = self._platform_seen if self._platform_seen is not None else setpoint
        return self._platform

    def vehicle(self, hold: bool, setpoint: Pose | None, pose: Pose) -> Pose | None:
        """The vehicle setpoint: the planner's while running; the vehicle's pose at the stop after."""
        if not hold:
            return setpoint
        if self._vehicle is None:
            self._vehicle = pose
        return self._vehicle


class SafetySupervisorComponent(Component):
    """The supervisor as an engine component (125 Hz by default).

    Input ports: the signal names given (default all of :data:`SIGNALS`), each holding None until a source
    is connected; ``adapters``: extra ports whose value a function turns into signals (a joint-state tuple
    into ``q`` and ``qd``, a command into ``q_cmd``, ``qd_cmd`` and ``controller_fault``); and
    ``<stream>_stamp`` for each watched stream (latest sample time, int ns). Output ports:
    ``stop_arm``, ``hold_platform``, ``hold_vehicle`` (bool, every tick), ``stop_reason`` (the stopping check
    or None) and ``events`` (the tuple of SafetyEvents recorded at this tick, emitted only when there are
    some, so a logger triggered on it wakes only then). Connect it after the arm controller (its outputs are
    checked too) with ordering connections: the stop flags are then out at the tick that saw the fault.
    """

    def __init__(
        self,
        supervisor: SafetySupervisor,
        name: str = "safety",
        rate_hz: float = 125.0,
        signals: Iterable[str] | None = None,
        adapters: Mapping[str, Callable[[Any], Mapping[str, Any]]] | None = None,
        priority: int = 0,
    ) -> None:
        names = list(SIGNALS if signals is None else signals)
        unknown = [n for n in names if n not in SIGNALS]
        if unknown:
            raise ValueError(f"unknown safety signals {unknown}; known: {', '.join(SIGNALS)}")
        self.supervisor = supervisor
        self.signal_ports = tuple(names)
        self.adapters = dict(adapters or {})
        self.stamp_ports = {f"{s}_stamp": s for s in supervisor.streams}
        self._adapter_items = tuple(self.adapters.items())
        self._stamp_items = tuple(self.stamp_ports.items())
        clash = set(self.adapters) & (set(self.signal_ports) | set(self.stamp_ports))
        if clash:
            raise ValueError(f"adapter ports {sorted(clash)} clash with signal or stamp ports")
        super().__init__(
            name,
            rate_hz=rate_hz,
            inputs=dict.fromkeys([*self.signal_ports, *self.adapters, *self.stamp_ports]),
            outputs={
                "stop_arm": False,
                "hold_platform": False,
                "hold_vehicle": False,
                "stop_reason": None,
                "events": (),
            },
            priority=priority,
        )
        self._verdict: SafetyOutput | None = None  # the last verdict and its outputs (stop flags, reason)
        self._outputs: dict[str, Any] = {}

    def reset(self) -> None:
        """Restart the supervisor's watchdogs at t = 0 and drop the last verdict."""
        self.supervisor.reset(0)
        self._verdict, self._outputs = None, {}

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The supervisor's verdict on this tick's signals (their adapters applied) and stream stamps:
        stop_arm, hold_platform, hold_vehicle, stop_reason, and the events of a tick that has any."""
        signals = {name: value for name in self.signal_ports if (value := inputs[name]) is not None}
        for port, adapt in self._adapter_items:
            if (value := inputs[port]) is not None:
                signals.update(adapt(value))
        stamps = {stream: inputs[port] for port, stream in self._stamp_items}
        verdict = self.supervisor.check(t_ns, signals, stamps)
        if verdict is not self._verdict:  # a quiet tick's verdict is the same object as the last one's
            self._verdict = verdict
            self._outputs = {
                "stop_arm": verdict.stop_arm,
                "hold_platform": verdict.hold_platform,
                "hold_vehicle": verdict.hold_vehicle,
                "stop_reason": verdict.stop_reason,
            }
            if verdict.events:
                return {**self._outputs, "events": verdict.events}
        return dict(self._outputs)
