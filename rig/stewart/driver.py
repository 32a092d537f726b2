"""CanStewartPlatform: the host side of the platform's CAN protocol (stewart.dbc) over python-can.

Every cycle (33 Hz) the driver sends Command (enable/stop/mode, the host heartbeat) and the current setpoint
pair (pose or leg lengths) with one rolling counter, and reads the controller's Status and feedback frames.
It counts Status frames missed (rolling-counter gaps), drops and counts malformed frames, and reports the
feedback stale when no Status arrived within ``stale_after_s`` of its clock.

Run it threaded (:meth:`start`, real time) or step it explicitly with :meth:`tick` (the co-simulation engine
does, with a simulation clock, so runs are reproducible).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig import vec3
from rig._periodic import BackgroundLoop
from rig.stewart.bus import INTERFACE as INPROCESS
from rig.stewart.bus import InProcessBus
from rig.stewart.geometry import (
    DEFAULT_GEOMETRY,
    StewartGeometry,
    leg_lengths_floats,
    workspace_violations_of,
)
from rig.stewart.interface import PlatformFault, PlatformState, PlatformStatus
from rig.stewart.protocol import (
    COUNTER_MODULO,
    FrameReader,
    StewartCanCodec,
    check_geometry_fits,
    pending_frames,
    pose_values,
)

DEFAULT_CHANNEL = "vms-hil-stewart"
MAX_FRAMES_PER_POLL = 256
# Status codes -> the enums (an unknown state is None, an unknown fault stays its code)
_STATES: dict[int, PlatformState] = {int(v): v for v in PlatformState}
_FAULTS: dict[int, PlatformFault] = {int(v): v for v in PlatformFault}


def open_bus(interface: str = "virtual", channel: str = DEFAULT_CHANNEL, **kwargs: Any) -> can.BusABC:
    """A python-can bus: python-can's in-process ``virtual`` bus by default, ``inprocess`` for
    :class:`rig.stewart.bus.InProcessBus` (the same contract, a cheap frame copy: the simulated rig's), any
    python-can interface by name (``socketcan`` with channel "can0", ``pcan`` with "PCAN_USBBUS1", ``kvaser``
    with 0, ...)."""
    if interface == "udp_multicast":
        raise ValueError("interface: udp_multicast sends through the default route; use 'virtual' in-process")
    if interface == INPROCESS:  # (python-can's too once the package's can.interface entry point names it)
        return InProcessBus(channel, **kwargs)
    return can.Bus(interface=interface, channel=channel, **kwargs)


class CanStewartPlatform:
    """The Stewart platform over CAN: implements :class:`rig.stewart.interface.StewartPlatform`."""

    rate_hz = 33.0

    def __init__(
        self,
        bus: can.BusABC,
        geometry: StewartGeometry = DEFAULT_GEOMETRY,
        stale_after_s: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
        codec: StewartCanCodec | None = None,
    ) -> None:
        if not stale_after_s > 0.0:
            raise ValueError(f"stale_after_s must be positive, got {stale_after_s!r}")
        self.bus = bus
        self.geometry = geometry
        self.stale_after_s = stale_after_s
        self.clock = clock
        self.codec = codec or StewartCanCodec()
        check_geometry_fits(self.codec, geometry)
        self._lock = threading.RLock()
        self._enable = False
        self._stop = False
        self._mode = 0  # 0 pose, 1 legs (Command.Mode)
        self._setpoint: tuple[str, tuple[float, ...]] | None = None  # (a key of PAIRS, its values)
        self._setpoint_legs: list[float] | None = None
        self._tx_counter = 0
        # feedback
        self._state: PlatformState | None = None
        self._fault: PlatformFault | int = PlatformFault.NONE
        self._clamped = False
        self._status_counter: int | None = None
        self._status_time: float | None = None
        self._reader = FrameReader(self.codec)
        # the last leg and pose feedback as their decoded values (the array and the Pose made when asked)
        self._legs: tuple[float, ...] | None = None
        self._pose_values: tuple[float, ...] | None = None
        self.counter_gaps = 0
        self.send_errors = 0
        self._background = BackgroundLoop.at_rate("stewart-driver", self.tick, self.rate_hz)

    @classmethod
    def open(
        cls,
        interface: str = "virtual",
        channel: str = DEFAULT_CHANNEL,
        geometry: StewartGeometry = DEFAULT_GEOMETRY,
        **bus_kwargs: Any,
    ) -> CanStewartPlatform:
        """The driver on a new bus (see :func:`open_bus`)."""
        return cls(open_bus(interface, channel, **bus_kwargs), geometry)

    # --- commands (sent with the next cycle) ---
    def enable(self) -> None:
        """Request the drives enabled (sent with the next cycle's Command); clears a stop."""
        with self._lock:
            self._enable, self._stop = True, False

    def disable(self) -> None:
        """Request the drives disabled (sent with the next cycle's Command)."""
        with self._lock:
            self._enable, self._stop = False, False

    def stop(self) -> None:
        """Request a controlled stop (sent with the next cycle's Command)."""
        with self._lock:
            self._stop = True

    def set_pose(self, pose: Pose) -> None:
        """Pose setpoint (platform in base). Raises ValueError naming the limit if outside the workspace."""
        self.set_pose_floats(vec3.vec(pose.position), vec3.mat(pose.rotation))

    def set_pose_floats(self, p: vec3.V3, R: vec3.M3) -> None:
        """:meth:`set_pose` of a pose as floats (position 3-tuple, row-major rotation 9-tuple; rig.vec3)."""
        if not math.isfinite(sum((*p, *R))):  # a NaN or an inf makes the sum non-finite (as would ~1e308)
            raise ValueError("pose must be finite")
        values = pose_values(p, R)  # X, Y, Z, roll, pitch, yaw: the workspace check's and the frames'
        legs = leg_lengths_floats(self.geometry, p, R)
        violations = workspace_violations_of(self.geometry, values, legs)
        if violations:
            v = violations[0]
            raise ValueError(
                f"pose outside the workspace: {v.name} = {v.value:.4g} not in [{v.lower}, {v.upper}]"
            )
        with self._lock:
            self._mode, self._setpoint = 0, ("PoseSetpoint", values)
            self._setpoint_legs = legs

    def set_leg_lengths(self, lengths: NDArray[np.float64]) -> None:
        """Leg-length setpoints (m). Raises ValueError if not 6 finite lengths within the stroke."""
        values = np.asarray(lengths, dtype=float)
        g = self.geometry
        if values.shape != (6,) or not np.all(np.isfinite(values)):
            raise ValueError(f"lengths must be 6 finite leg lengths, got {lengths!r}")
        if np.any(values < g.leg_min) or np.any(values > g.leg_max):
            raise ValueError(f"lengths must be within the stroke [{g.leg_min}, {g.leg_max}] m, got {values}")
        with self._lock:
            self._mode, self._setpoint = 1, ("LegSetpoint", tuple(values.tolist()))
            self._setpoint_legs = values.tolist()

    @property
    def setpoint_leg_lengths(self) -> NDArray[np.float64] | None:
        """The leg lengths (m) of the current setpoint: those given, or the inverse kinematics of the pose
        given (the pose's exact legs, before the DBC's quantisation); None before any setpoint."""
        with self._lock:
            return None if self._setpoint_legs is None else np.array(self._setpoint_legs)

    # --- the cycle ---
    def tick(self) -> None:
        """One 33 Hz cycle: read what arrived, then send Command and the setpoint."""
        self.poll()
        self.send_cycle()

    def send_cycle(self) -> None:
        """Send one cycle: Command (enable, stop, mode, counter) and the pose or leg setpoint."""
        with self._lock:
            counter = self._tx_counter
            self._tx_counter = (counter + 1) % COUNTER_MODULO
            command = (int(self._enable), int(self._stop), self._mode)  # Enable, Stop, Mode
            frames = [self.codec.encode_values("Command", command, counter)]
            if self._setpoint is not None:
                frames += self.codec.encode_pair_values(*self._setpoint, counter)
        for frame in frames:
            try:
                self.bus.send(frame)
            except can.CanError:  # bus off, TX buffer full: counted; the next cycle sends a fresh setpoint
                with self._lock:
                    self.send_errors += 1

    def poll(self, max_frames: int = MAX_FRAMES_PER_POLL) -> int:
        """Handle the frames waiting on the bus (at most ``max_frames``, no blocking); returns how many."""
        handled = 0
        with self._lock:  # (once for the poll: the bus's recv does not block)
            for frame in pending_frames(self.bus, max_frames):
                handled += 1
                self._take(frame)
        return handled

    def handle_frame(self, frame: can.Message) -> None:
        """Take one received frame; malformed frames of ours are counted and dropped, never raised."""
        with self._lock:
            self._take(frame)

    def _take(self, frame: can.Message) -> None:
        decoded = self._reader.read_values(frame)
        if decoded is None:
            return
        name, values, counter = decoded
        if name == "Status":
            if self._status_counter is not None:
                self.counter_gaps += (counter - self._status_counter - 1) % COUNTER_MODULO
            self._status_counter = counter
            self._status_time = self.clock()
            state, _, clamped, fault = values  # State, Mode, SetpointClamped, Fault
            self._state = _STATES.get(int(state))
            self._fault = _FAULTS.get(int(fault), int(fault))
            self._clamped = bool(clamped)
        elif name == "LegFeedback":
            self._legs = values
        elif name == "PoseFeedback":
            self._pose_values = values

    @property
    def malformed_frames(self) -> int:
        """Frames of ours dropped for a bad length, checksum or content."""
        return self._reader.malformed_frames

    def read_status(self) -> PlatformStatus:
        """The last feedback (state, fault, legs, pose) and the link's health (counter gaps, malformed
        frames, stale)."""
        with self._lock:
            age = float("inf") if self._status_time is None else self.clock() - self._status_time
            return PlatformStatus(
                self._state,
                self._fault,
                self._clamped,
                None if self._legs is None else np.array(self._legs),
                self._pose_values,
                self._status_counter,
                self.counter_gaps,
                self._reader.malformed_frames,
                age > self.stale_after_s,
                age,
                self.send_errors,
            )

    # --- real-time mode ---
    def start(self) -> None:
        """Run :meth:`tick` at 33 Hz in a thread (real-time mode) until :meth:`close`."""
        self._background.start()

    def close(self) -> None:
        """Stop the thread (if any) and shut the bus down."""
        self._background.stop()
        self.bus.shutdown()
