"""InProcessBus: a python-can bus between the objects of one process, for the simulated rig's CAN link.

The same contract as python-can's ``virtual`` interface (``can.interfaces.virtual.VirtualBus``): every bus
opened on a channel receives, in order, what the others on that channel send; each receiver gets its own
copy of the frame (the sender may reuse or mutate its Message, and one receiver cannot alter another's);
the received frame carries the send time (``time.time()``, or the sender's timestamp with
``preserve_timestamps``), the channel and ``is_rx``. What differs is the cost: VirtualBus copies a frame with
``copy.deepcopy`` and queues it through ``queue.Queue`` (~23 us a frame sent and received here, the largest
item of the platform's 33 Hz cycle); this bus copies it with one ``can.Message`` construction over a fresh
``bytearray`` of the payload and queues it in a ``queue.SimpleQueue`` (~3 us).

The two interfaces do not share channels: both ends of a link open the same interface
(:func:`rig.stewart.driver.open_bus` with ``interface="inprocess"``).
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import can

#: The interface name (:func:`rig.stewart.driver.open_bus`; python-can's ``can.interface`` entry point).
INTERFACE = "inprocess"


class _Channel:
    """The buses open on one channel; ``members`` is replaced, never mutated, so a sender iterates a
    consistent snapshot while another thread opens or shuts down a bus."""

    def __init__(self) -> None:
        self.members: tuple[InProcessBus, ...] = ()


_channels: dict[Any, _Channel] = {}
_channels_lock = threading.Lock()


def received_copy(msg: can.Message, timestamp: float, channel: Any, is_rx: bool) -> can.Message:
    """The frame as a receiver gets it: every field of ``msg`` with its own payload buffer, stamped with
    ``timestamp``, ``channel`` and ``is_rx`` (what VirtualBus's deepcopy-and-stamp gives)."""
    # positional, in can.Message's parameter order (half the cost of keywords; the field-by-field test
    # against VirtualBus in tests/rig/stewart catches a change of that order)
    return can.Message(
        timestamp,
        msg.arbitration_id,
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.is_error_frame,
        channel,
        msg.dlc,
        bytearray(msg.data),
        msg.is_fd,
        is_rx,
        msg.bitrate_switch,
        msg.error_state_indicator,
    )


class InProcessBus(can.BusABC):
    """A python-can bus on ``channel`` shared by the InProcessBus objects of this process (module docstring).

    ``receive_own_messages``: also receive what this bus sends; ``preserve_timestamps``: deliver the sent
    frame's own timestamp instead of the send time; ``can_filters`` as every python-can bus takes them.
    """

    def __init__(
        self,
        channel: Any = "channel-0",
        receive_own_messages: bool = False,
        preserve_timestamps: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel}"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        # frames received, in order (queue.SimpleQueue: C, thread-safe, a blocking get); None wakes a reader
        # blocked in recv when the bus shuts down
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self._open = True
        with _channels_lock:
            self._channel = _channels.setdefault(channel, _Channel())
            self._channel.members = (*self._channel.members, self)

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver a copy of ``msg`` to every other bus on the channel (and to this one if it receives its
        own messages). Never blocks: the receive queues are unbounded, as VirtualBus's by default."""
        if not self._open:
            self._check_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        for bus in self._channel.members:
            if bus is not self:
                bus._queue.put(received_copy(msg, timestamp, self.channel_id, True))
            elif self.receive_own_messages:
                bus._queue.put(received_copy(msg, timestamp, self.channel_id, False))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that passes the filters: one already queued at once (BusABC.recv's loop without
        its clock reads and debug log: polling an empty bus costs ~0.2 us, VirtualBus ~3.4), else as
        BusABC.recv waits for one (``timeout`` s, None: indefinitely)."""
        if not self._open:
            self._check_open()
        frames = self._queue
        while not frames.empty():
            try:
                msg = frames.get_nowait()
            except queue.Empty:  # another reader of this bus took it
                break
            # (BusABC._matches_filters passes every frame when no filter is set: not called then)
            if msg is not None and (self._filters is None or self._matches_filters(msg)):
                return msg
        if timeout is not None and timeout <= 0.0:
            return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        try:  # (timeout None: wait indefinitely)
            return self._queue.get(timeout=None if timeout is None else max(timeout, 0.0)), False
        except queue.Empty:
            return None, False

    def shutdown(self) -> None:
        """Leave the channel (frames sent from now on are not queued here) and wake a blocked reader."""
        super().shutdown()
        if not self._open:
            return
        self._open = False
        with _channels_lock:
            members = tuple(bus for bus in self._channel.members if bus is not self)
            self._channel.members = members
            if not members and _channels.get(self.channel_id) is self._channel:
                del _channels[self.channel_id]
        self._queue.put(None)
