"""Fault injectors: the faults of a FaultSchedule (hil.safety.faults) made to happen, where they happen.

On the real protocol where the rig has one: a python-can bus wrapper for the platform's CAN link, a UDP
relay for the Net F/T's RDT stream and for MAVLink links, the rig.camera Camera and vehicle_models
VehicleModel interfaces wrapped, the simulated platform controller's ``stuck_legs`` hook; and value faults
(NaN, noise spikes) on a tick's named signals.
"""

from __future__ import annotations

import socket
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import can
import numpy as np

from hil.engine.clock import NS_PER_S
from hil.safety.faults import FaultSchedule


# --- value faults ------------------------------------------------------------------------------------------
class SignalFaults:
    """Value faults on a tick's named signals, and value-level stream losses.

    :meth:`apply` returns the signals with NaN readings and noise spikes applied (changed arrays are copies;
    the input is not mutated). :meth:`drops` says whether a stream's sample at ``t_ns`` is lost
    ("ft" -> ft_loss, "camera" -> camera_dropout, "mavlink" -> mavlink_loss, "can" -> can_loss).
    """

    STREAM_KINDS: Mapping[str, str] = {
        "ft": "ft_loss",
        "camera": "camera_dropout",
        "mavlink": "mavlink_loss",
        "can": "can_loss",
    }

    def __init__(self, schedule: FaultSchedule) -> None:
        self.schedule = schedule

    def drops(self, stream: str, t_ns: int) -> bool:
        """Whether ``stream``'s reading is lost at ``t_ns`` (its loss fault); ValueError for an unknown
        stream."""
        kind = self.STREAM_KINDS.get(stream)
        if kind is None:
            raise ValueError(f"stream must be one of {', '.join(self.STREAM_KINDS)}, got {stream!r}")
        return self.schedule.lose(t_ns, kind)

    def apply(self, t_ns: int, signals: Mapping[str, Any]) -> dict[str, Any]:
        """A copy of ``signals`` with the NaN and noise-spike faults active at ``t_ns`` applied."""
        out = dict(signals)
        for i, f in self.schedule.active_indexed(t_ns, ("nan", "noise_spike")):
            if f.signal not in out or out[f.signal] is None:
                continue
            value = np.array(out[f.signal], dtype=float)  # a copy
            if f.kind == "nan":
                value[...] = np.nan
            else:
                rng = self.schedule.rng(i)
                if f.rate < 1.0 and not rng.random() < f.rate:
                    continue
                flat = value.reshape(-1)
                axis = f.axis if f.axis is not None else int(rng.integers(flat.size))
                if axis >= flat.size:
                    raise ValueError(
                        f"noise_spike axis {axis} is beyond signal {f.signal!r} ({flat.size} values)"
                    )
                flat[axis] += f.magnitude * (1.0 if rng.random() < 0.5 else -1.0)
            out[f.signal] = value
        return out


# --- CAN: a python-can bus wrapper -------------------------------------------------------------------------
class ImpairedCanBus(can.BusABC):
    """A python-can bus that loses and delays frames of the bus it wraps (the host's side of the link).

    ``command`` is what the host sends (:meth:`send`), ``feedback`` what it receives (:meth:`recv`). A lost
    frame is gone; a delayed one is held and released, in order, once ``clock()`` (sim ns) passes its due
    time: sent frames at the next send/recv call, received frames at the next recv. Counters: ``lost_tx``,
    ``lost_rx``, ``delayed_tx``, ``delayed_rx``.
    """

    def __init__(self, bus: can.BusABC, schedule: FaultSchedule, clock: Callable[[], int]) -> None:
        self.bus = bus
        self.schedule = schedule
        self.clock = clock
        self._tx: deque[tuple[int, can.Message]] = deque()
        self._rx: deque[tuple[int, can.Message]] = deque()
        self.lost_tx = self.lost_rx = self.delayed_tx = self.delayed_rx = 0
        self.channel_info = f"impaired {getattr(bus, 'channel_info', 'bus')}"
        super().__init__(channel=getattr(bus, "channel", None))

    def _release_tx(self, now: int) -> None:
        while self._tx and self._tx[0][0] <= now:
            self.bus.send(self._tx.popleft()[1])

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` subject to the schedule: lost, held back by the CAN delay, or passed on."""
        now = self.clock()
        self._release_tx(now)
        if self.schedule.lose(now, "can_loss", "command"):
            self.lost_tx += 1
            return
        delay = self.schedule.delay_ns(now, "command")
        if delay or self._tx:  # a frame behind a delayed one waits too: CAN keeps order
            self.delayed_tx += bool(delay)
            self._tx.append((now + delay, msg))
            self._release_tx(now)
            return
        self.bus.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        now = self.clock()
        self._release_tx(now)
        # take what the wire has, subject to this instant's faults
        for _ in range(1024):
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            self._take(now, msg)
        if not (self._rx and self._rx[0][0] <= now) and timeout != 0.0:
            # a blocking read: wait on the wrapped bus (in chunks when waiting indefinitely)
            msg = self.bus.recv(timeout=0.1 if timeout is None else timeout)
            if msg is not None:
                self._take(now, msg)
        if self._rx and self._rx[0][0] <= now:
            return self._rx.popleft()[1], False
        return None, False

    def _take(self, now: int, msg: can.Message) -> None:
        if self.schedule.lose(now, "can_loss", "feedback"):
            self.lost_rx += 1
            return
        delay = self.schedule.delay_ns(now, "feedback")
        self.delayed_rx += bool(delay)
        self._rx.append((now + delay, msg))

    def shutdown(self) -> None:
        """Shut down this bus and the bus it wraps."""
        super().shutdown()
        self.bus.shutdown()


# --- UDP: a lossy relay ------------------------------------------------------------------------------------
class LossyUdpRelay:
    """A UDP relay on 127.0.0.1 between a client and a device, losing the device's datagrams.

    The client talks to ``(host, port)`` of the relay as if it were the device; :meth:`pump` forwards what
    is waiting both ways, the device's datagrams subject to ``kind`` losses at ``t_ns`` (``ft_loss`` for the
    Net F/T's RDT records, ``mavlink_loss`` for a MAVLink link). Counters ``forwarded`` and ``lost``.
    """

    MAX_DATAGRAMS = 4096

    def __init__(
        self, device: tuple[str, int], schedule: FaultSchedule, kind: str, host: str = "127.0.0.1"
    ) -> None:
        if kind not in ("ft_loss", "mavlink_loss"):
            raise ValueError(f"kind must be 'ft_loss' or 'mavlink_loss', got {kind!r}")
        self.device = device
        self.schedule = schedule
        self.kind = kind
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the client
        self.front.bind((host, 0))
        self.front.setblocking(False)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the device
        self.back.bind((host, 0))
        self.back.setblocking(False)
        self.host, self.port = self.front.getsockname()
        self._client: tuple[str, int] | None = None
        self.forwarded = 0
        self.lost = 0

    @staticmethod
    def _drain(sock: socket.socket, limit: int) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        for _ in range(limit):
            try:
                out.append(sock.recvfrom(65535))
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break
        return out

    def pump(self, t_ns: int) -> int:
        """Forward every datagram waiting (bounded); returns how many were forwarded."""
        forwarded = 0
        for data, sender in self._drain(self.front, self.MAX_DATAGRAMS):
            self._client = sender
            self.back.sendto(data, self.device)
            forwarded += 1
        for data, _ in self._drain(self.back, self.MAX_DATAGRAMS):
            if self._client is None:
                continue
            if self.schedule.lose(t_ns, self.kind):
                self.lost += 1
                continue
            try:
                self.front.sendto(data, self._client)
                forwarded += 1
            except OSError:
                pass  # the client went away
        self.forwarded += forwarded
        return forwarded

    def close(self) -> None:
        """Close both of the relay's sockets."""
        self.front.close()
        self.back.close()


# --- camera, vehicle, platform -----------------------------------------------------------------------------
class DroppingCamera:
    """A rig.camera.interface.Camera whose frames are lost during ``camera_dropout`` faults."""

    def __init__(self, camera: Any, schedule: FaultSchedule) -> None:
        self.camera = camera
        self.schedule = schedule
        self.rate_hz = camera.rate_hz
        self.dropped = 0

    def capture(self, t_ns: int) -> Any:
        """The wrapped camera's frame, or None (counted in ``dropped``) during a camera dropout."""
        if self.schedule.lose(t_ns, "camera_dropout"):
            self.dropped += 1
            return None
        return self.camera.capture(t_ns)

    def close(self) -> None:
        """Close the wrapped camera."""
        self.camera.close()

    def __getattr__(self, name: str) -> Any:  # the wrapped camera's other attributes (covariance, ...)
        return getattr(self.camera, name)


class LossyLink:
    """A MAVLink link (hil.mavlink.Link: ``mav``, ``poll``, ``close``) whose received messages are lost
    during ``mavlink_loss`` faults at ``clock()`` (sim ns): the in-memory link of a lockstep run, or a
    socket link (for which :class:`LossyUdpRelay` does the same on the wire). Counter ``lost``."""

    def __init__(self, link: Any, schedule: FaultSchedule, clock: Callable[[], int]) -> None:
        self.link = link
        self.mav = link.mav
        self.schedule = schedule
        self.clock = clock
        self.lost = 0

    def poll(self, max_messages: int = 256) -> list[Any]:
        """The wrapped link's messages, less those lost to an active ``mavlink_loss`` fault."""
        now = self.clock()
        kept = []
        for msg in self.link.poll(max_messages):
            if self.schedule.lose(now, "mavlink_loss"):
                self.lost += 1
            else:
                kept.append(msg)
        return kept

    def close(self) -> None:
        """Close the wrapped link."""
        self.link.close()

    def __getattr__(self, name: str) -> Any:  # local_port, rejected, ... of the wrapped link
        return getattr(self.link, name)


class FmuStepError(RuntimeError):
    """A vehicle step failed (what vehicle_models.fmu.FmuVehicle raises when doStep fails)."""


class FailingVehicle:
    """A vehicle_models VehicleModel whose step raises :class:`FmuStepError` during ``fmu_error`` faults.

    A step fails if it is called at a time within a fault's window: ``clock()`` (ns) if given, else the sum
    of the steps since :meth:`reset` including this one (each dt rounded to ns) - the engine's tick that
    calls the step of [t - dt, t].
    """

    def __init__(self, vehicle: Any, schedule: FaultSchedule, clock: Callable[[], int] | None = None) -> None:
        self.vehicle = vehicle
        self.schedule = schedule
        self.clock = clock
        self.rate_hz = vehicle.rate_hz
        self._t_ns = 0

    @property
    def t_ns(self) -> int:
        """The sim time of the current (or last) step call, ns."""
        return self.clock() if self.clock is not None else self._t_ns

    def reset(self, pose: Any) -> None:
        """Reset the wrapped vehicle at ``pose`` and the fault clock to 0."""
        self._t_ns = 0
        self.vehicle.reset(pose)

    def step(self, dt: float, inputs: Any) -> Any:
        """The wrapped vehicle's step, or FmuStepError while an ``fmu_error`` fault is active."""
        self._t_ns += round(dt * NS_PER_S)  # a failed step is a step attempted: the next one is at t + dt
        t_ns = self.clock() if self.clock is not None else self._t_ns
        if self.schedule.fmu_error(t_ns):
            raise FmuStepError(f"FMU doStep at t = {t_ns / NS_PER_S:.6g} s failed (injected fault)")
        return self.vehicle.step(dt, inputs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.vehicle, name)


class StuckLegs:
    """Holds the legs of ``stuck_leg`` faults on a SimulatedStewartController (its ``stuck_legs`` hook):
    call :meth:`apply` before each controller step."""

    def __init__(self, schedule: FaultSchedule) -> None:
        self.schedule = schedule

    def apply(self, t_ns: int, controller: Any) -> set[int]:
        """Tell the platform ``controller`` which legs are stuck at ``t_ns``; returns them (0-based)."""
        stuck = self.schedule.stuck_legs(t_ns)
        controller.stuck_legs = frozenset(stuck)
        return stuck
