"""SimulatedStewartController: the platform's controller as a twin, on the same CAN bus as the driver.

It speaks the controller's side of stewart.dbc: takes Command and the setpoint pairs, moves six actuators
(first-order lag with time constant ``time_constant_s``, rate-limited to the geometry's ``leg_rate_max``, held
within the stroke) and answers every cycle with Status (rolling counter), leg feedback and the pose from
forward kinematics of the measured legs. Command is the host's heartbeat: enabled and no Command for
``watchdog_s`` -> FAULT (setpoint timeout), legs held. Stop latches until a Command with Enable = 0.

:meth:`step` processes the pending frames and advances the actuators by ``dt`` without threads (the
co-simulation engine calls it, deterministically); :meth:`start` runs it at 33 Hz in a thread.
"""

from __future__ import annotations

import functools
import math
import threading

import can
import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig import vec3
from rig._periodic import BackgroundLoop
from rig.native import FK_CONVERGED
from rig.stewart.geometry import (
    DEFAULT_GEOMETRY,
    FK_MAX_ITERATIONS,
    ForwardKinematicsError,
    StewartGeometry,
    forward_kinematics_floats,
)
from rig.stewart.interface import PlatformFault, PlatformState
from rig.stewart.protocol import (
    COUNTER_MODULO,
    FrameReader,
    StewartCanCodec,
    check_geometry_fits,
    pending_frames,
    pose_values,
)

MAX_FRAMES_PER_STEP = 256
# the states the cycle compares with, as module names: an enum member read from its class costs ~0.35 us
# (Python 3.11), several a cycle
_DISABLED, _ENABLED, _STOPPED = PlatformState.DISABLED, PlatformState.ENABLED, PlatformState.STOPPED
_FEEDBACK = ("LegFeedback", "PoseFeedback")  # the feedback pairs, encoded together
#: The forward kinematics' tolerance on the legs (m): the measured pose's
FK_TOLERANCE = 1e-10


class SimulatedStewartController:
    """A simulated platform controller listening on ``bus`` (see the module docstring)."""

    rate_hz = 33.0

    def __init__(
        self,
        bus: can.BusABC,
        geometry: StewartGeometry = DEFAULT_GEOMETRY,
        time_constant_s: float = 0.05,
        watchdog_s: float = 0.25,
        codec: StewartCanCodec | None = None,
    ) -> None:
        for name, value in (("time_constant_s", time_constant_s), ("watchdog_s", watchdog_s)):
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.bus = bus
        self.geometry = geometry
        self.time_constant_s = time_constant_s
        self.watchdog_s = watchdog_s
        self.codec = codec or StewartCanCodec()
        check_geometry_fits(self.codec, geometry)
        self._lock = threading.RLock()
        self.state = PlatformState.DISABLED
        self.fault = PlatformFault.NONE
        self.mode = 0
        self.setpoint_clamped = False
        self.time_s = 0.0
        # the actuators and the pose on floats (the 33 Hz cycle's; rig.vec3's reason), numpy at the API
        self._legs: list[float] = geometry.home_leg_lengths().tolist()
        self._target = list(self._legs)
        home = geometry.home_pose()
        self._pose_floats: tuple[vec3.V3, vec3.M3] = (vec3.vec(home.position), vec3.mat(home.rotation))
        self._pose: Pose | None = home
        self._last_command_s: float | None = None
        self._tx_counter = 0
        self._reader = FrameReader(self.codec)
        # the actuators' limits of the last step after the dt, time constant and geometry they were made for
        self._limits: tuple[float, float, StewartGeometry | None, tuple[float, ...]] = (
            math.nan,
            math.nan,
            None,
            (),
        )
        one_period = functools.partial(self.step, 1.0 / self.rate_hz)
        self._background = BackgroundLoop.at_rate("stewart-sim", one_period, self.rate_hz)
        #: Legs (0-based) whose actuator does not move - a fault-injection hook (hil.safety.faults.StuckLegs).
        self.stuck_legs: frozenset[int] = frozenset()

    @property
    def leg_lengths(self) -> NDArray[np.float64]:
        """The true (simulated) leg lengths, m."""
        with self._lock:
            return np.array(self._legs)

    @property
    def malformed_frames(self) -> int:
        """Frames of ours dropped for a bad length, checksum or content."""
        return self._reader.malformed_frames

    @property
    def pose(self) -> Pose:
        """The true platform pose in the base frame (FK of the true legs) - what the world physics carries."""
        with self._lock:
            if self._pose is None:
                self._pose = vec3.pose(*self._pose_floats)
            return self._pose

    def pose_floats(self) -> tuple[vec3.V3, vec3.M3]:
        """:attr:`pose` as floats: (position 3-tuple, row-major rotation 9-tuple; rig.vec3)."""
        with self._lock:
            return self._pose_floats

    def step(self, dt: float) -> None:
        """Process the pending frames, advance the actuators by ``dt`` seconds, send this cycle's feedback."""
        if not np.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        with self._lock:
            for frame in pending_frames(self.bus, MAX_FRAMES_PER_STEP):
                self._handle(frame)
            self.time_s += dt
            self._watchdog()
            self._move_actuators(dt)
            frames = self._feedback_frames()
        for frame in frames:
            self.bus.send(frame)

    def _handle(self, frame: can.Message) -> None:
        decoded = self._reader.read_values(frame)
        if decoded is None:
            return
        name, values, _ = decoded
        if name == "Command":
            self._last_command_s = self.time_s
            enable, stop, mode = values  # Enable, Stop, Mode
            if not enable:
                self.state, self.fault = _DISABLED, PlatformFault.NONE
            elif stop and self.state in (_DISABLED, _ENABLED):
                self.state = _STOPPED
            elif self.state == _DISABLED:
                self.state = _ENABLED
            if self.state != _ENABLED:
                self._target = list(self._legs)  # hold where the legs are
            self.mode = int(mode)
        elif self.state == _ENABLED:  # setpoints count only while enabled
            if name == "PoseSetpoint":  # (its legs in the core: rpy_rows and the legs, the same floats)
                self._set_target(self.geometry.native_kinematics().pose_lengths(values))
            elif name == "LegSetpoint":
                self._set_target(list(values))

    def _set_target(self, legs: list[float]) -> None:
        g = self.geometry
        shortest, longest = g.leg_min, g.leg_max
        # min(max(length, shortest), longest) written out (the same comparisons, the same floats)
        clamped = [longest if longest < x else x for x in [shortest if shortest > v else v for v in legs]]
        self.setpoint_clamped = clamped != legs
        self._target = clamped

    def _watchdog(self) -> None:
        if self.state != _ENABLED or self._last_command_s is None:
            return
        if self.time_s - self._last_command_s > self.watchdog_s:
            self.state, self.fault = PlatformState.FAULT, PlatformFault.SETPOINT_TIMEOUT
            self._target = list(self._legs)

    def _move_actuators(self, dt: float) -> None:
        """First-order lag towards the target (exact discretisation), rate-limited, within the stroke; then
        the pose by forward kinematics of the legs reached, from the last pose. Both in one call of the
        compiled core (rig.native.StewartKinematics.actuate: Python's min/max and the FK's iterations, the
        same numbers); an FK that does not converge there is taken again by forward_kinematics_floats
        (its least-squares step at a singular Jacobian), from home if it fails."""
        g = self.geometry
        made_for_dt, made_for_tau, made_for, limits = self._limits
        # (the same dt every cycle: made again only when it, the time constant or the geometry changes)
        if made_for_dt != dt or made_for_tau != self.time_constant_s or made_for is not g:
            gain = 1.0 - math.exp(-dt / self.time_constant_s)
            limits = (gain, g.leg_rate_max * dt, g.leg_min, g.leg_max)
            self._limits = (dt, self.time_constant_s, g, limits)
        stuck = sum(1 << i for i in self.stuck_legs if 0 <= i < 6) if self.stuck_legs else 0
        p, R = self._pose_floats
        status, moved = g.native_kinematics().actuate(
            self._legs, self._target, stuck, limits, p, R, FK_TOLERANCE, FK_MAX_ITERATIONS
        )
        self._legs = legs = list(moved[:6])
        if status == FK_CONVERGED:
            self._pose_floats = (moved[6:9], moved[9:18])  # type: ignore[assignment]
        else:
            try:
                self._pose_floats = forward_kinematics_floats(g, legs, p, R, tol=FK_TOLERANCE)
            except ForwardKinematicsError:
                home = g.home_pose()
                self._pose_floats = forward_kinematics_floats(
                    g, legs, vec3.vec(home.position), vec3.mat(home.rotation), tol=FK_TOLERANCE
                )
        self._pose = None  # made when asked (the pose property)

    def _feedback_frames(self) -> list[can.Message]:
        counter = self._tx_counter
        self._tx_counter = (counter + 1) % COUNTER_MODULO
        status = (int(self.state), self.mode, int(self.setpoint_clamped), int(self.fault))
        codec = self.codec
        return [
            codec.encode_values("Status", status, counter),  # State, Mode, SetpointClamped, Fault
            *codec.encode_frames(_FEEDBACK, (*self._legs, *pose_values(*self._pose_floats)), counter),
        ]

    def start(self) -> None:
        """Run :meth:`step` at 33 Hz in a thread until :meth:`close`."""
        self._background.start()

    def close(self) -> None:
        """Stop the thread (if any) and shut the bus down."""
        self._background.stop()
        self.bus.shutdown()
