"""MAVLink 2 transport shared by the aerial vehicle adapter and the multirotor emulator (pymavlink).

Two links with one small interface (``mav`` to encode and send, ``poll()`` to receive):
- ``SocketLink``: a pymavlink connection string (``udpin:127.0.0.1:14540``, ``udpout:...``, ``tcp:...``), for
  a separate process (``hil mavsim``, PX4 or ArduPilot SITL, a real autopilot).
- ``memory_link_pair()``: two ends joined in memory, for lockstep co-simulation in one process. The bytes
  are real MAVLink 2 frames (encoded, optionally signed, parsed), only the socket is left out.

Also here: the autopilot conventions both ends must agree on (PX4 offboard / ArduPilot guided custom modes,
the SET_POSITION_TARGET_LOCAL_NED type masks) and MAVLink 2 message signing.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # pymavlink picks the wire protocol when mavutil is first imported

import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink import mavutil

from hil.errors import BadInputError

mavlink: Any = mavutil.mavlink
if mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported elsewhere before MAVLINK20 was set
    raise ImportError("pymavlink was imported with MAVLink 1; import hil.mavlink before pymavlink.mavutil")

POSITION_TYPE_MASK = 3576
"""SET_POSITION_TARGET_LOCAL_NED: use x, y, z only (velocity, acceleration, yaw, yaw rate ignored)."""
POSITION_YAW_TYPE_MASK = POSITION_TYPE_MASK & ~mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
"""2552: position and yaw (yaw rate ignored); what the aerial vehicle streams."""
VELOCITY_TYPE_MASK = 3527
"""vx, vy, vz only (ArduPilot guided velocity control; re-sent about every 1 s)."""

OFFBOARD_UDP_PORT = 14540
"""The UDP port of PX4 SITL's offboard API (MAVSDK's default): the companion computer listens on it
(``udpin``), the autopilot, or ``hil mavsim``, sends to it (``udpout``)."""

VEHICLE_SYSTEM_ID = 1
AUTOPILOT_COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
SIGNING_KEY_BYTES = 32


@dataclass(frozen=True)
class AutopilotFlavor:
    """How an autopilot names its modes: HEARTBEAT.custom_mode values and MAV_CMD_DO_SET_MODE parameters.

    PX4 packs custom_mode as main_mode << 16 | sub_mode << 24 (px4_custom_mode.h): OFFBOARD is main mode 6,
    HOLD is AUTO (4) / LOITER (3). ArduPilot Copter numbers its modes: GUIDED 4, LOITER 5.
    """

    name: str
    autopilot: int  # HEARTBEAT.autopilot (MAV_AUTOPILOT)
    offboard_mode: int  # custom_mode of the mode that follows SET_POSITION_TARGET_LOCAL_NED
    hold_mode: int  # custom_mode of the failsafe hold
    offboard_name: str
    hold_name: str

    def custom_mode_from_command(self, param2: float, param3: float) -> int:
        """custom_mode from MAV_CMD_DO_SET_MODE's param2 (main / mode number) and param3 (PX4 sub mode)."""
        if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return (int(param2) << 16) | (int(param3) << 24)
        return int(param2)

    def command_params(self, custom_mode: int) -> tuple[float, float]:
        """param2, param3 of MAV_CMD_DO_SET_MODE selecting ``custom_mode``."""
        if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return float((custom_mode >> 16) & 0xFF), float((custom_mode >> 24) & 0xFF)
        return float(custom_mode), 0.0

    def mode_name(self, custom_mode: int) -> str:
        """The name of a custom_mode value (the offboard / hold names, else "custom mode N")."""
        names = {self.offboard_mode: self.offboard_name, self.hold_mode: self.hold_name}
        return names.get(custom_mode, f"custom mode {custom_mode}")


PX4 = AutopilotFlavor("px4", mavlink.MAV_AUTOPILOT_PX4, 6 << 16, (4 << 16) | (3 << 24), "OFFBOARD", "HOLD")
ARDUPILOT = AutopilotFlavor("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 4, 5, "GUIDED", "LOITER")
FLAVORS = {f.name: f for f in (PX4, ARDUPILOT)}


def flavor_of(autopilot: int) -> AutopilotFlavor:
    """The flavor of a HEARTBEAT.autopilot value (PX4 or ArduPilot)."""
    for flavor in FLAVORS.values():
        if flavor.autopilot == autopilot:
            return flavor
    raise BadInputError(f"unsupported autopilot type {autopilot} in HEARTBEAT (supported: PX4, ArduPilot)")


class Link(Protocol):
    """One end of a MAVLink connection: ``mav.<message>_send(...)`` sends, ``poll()`` receives."""

    mav: Any
    rejected: int  # frames dropped: bad data (CRC, junk, bad or missing signature), unknown message ids

    def poll(self, max_messages: int = 256) -> list[Any]:
        """The messages received since the last poll (at most ``max_messages``), without blocking."""
        ...

    def close(self) -> None:
        """Close the link."""
        ...


class SocketLink:
    """A pymavlink connection (``mavutil.mavlink_connection``) as a Link.

    ``udpin:HOST:PORT`` listens (port 0: any free port, see ``local_port``) and answers the last sender;
    ``udpout:HOST:PORT`` sends to it. The connection is opened here and never blocks afterwards.
    """

    def __init__(self, connection: str, source_system: int, source_component: int) -> None:
        if not connection or ":" not in connection:
            raise BadInputError(f"MAVLink connection {connection!r}: expected e.g. udpin:127.0.0.1:14540")
        try:
            self._conn = mavutil.mavlink_connection(
                connection,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=False,
            )
        except (OSError, ValueError) as exc:
            raise BadInputError(f"MAVLink connection {connection!r}: {exc}") from None
        self.connection = connection
        self.mav = self._conn.mav
        self.rejected = 0
        self._datagrams = isinstance(self._conn, mavutil.mavudp)

    @property
    def local_port(self) -> int:
        """The bound local port (for udpin with port 0)."""
        return int(self._conn.port.getsockname()[1])

    def poll(self, max_messages: int = 256) -> list[Any]:
        """Up to ``max_messages`` parsed messages, without blocking; bad frames count in ``rejected``.

        Over UDP each datagram is parsed on its own (``parse_datagram``); over a byte stream (tcp) frames
        are taken from pymavlink's stream parser."""
        out: list[Any] = []
        for _ in range(max_messages):
            try:
                data = self._conn.recv() if self._datagrams else None
                msg = None if self._datagrams else self._conn.recv_match(blocking=False)
            except OSError:  # e.g. ECONNREFUSED from a udpout peer that went away
                break
            if self._datagrams:
                if not data:
                    break
                messages = parse_datagram(self.mav, data)
            elif msg is None:
                break
            else:
                messages = [msg]
            for message in messages:
                if is_valid_message(message):
                    if self._datagrams:  # recv_match's bookkeeping (last sender, message table)
                        self._conn.post_message(message)
                    out.append(message)
                else:
                    self.rejected += 1
            if len(out) >= max_messages:
                break
        return out

    def close(self) -> None:
        """Close the socket."""
        self._conn.close()


def parse_datagram(mav: Any, data: bytes) -> list[Any]:
    """The MAVLink frames of one datagram (or one in-memory chunk), parsed from an empty parser buffer.

    Over UDP a frame never spans two datagrams, but pymavlink's parser is a byte stream: a truncated or
    garbled datagram would otherwise swallow the start of the next good frame (measured: 14 of 20 good
    heartbeats lost behind malformed datagrams). Starting each datagram afresh confines the damage to it.
    """
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    return mav.parse_buffer(data) or []


def is_valid_message(msg: Any) -> bool:
    """False for what the parser hands back but no one should act on: bad data (CRC, signature, junk) and
    frames whose message id this dialect does not know."""
    return msg.get_type() != "BAD_DATA" and not isinstance(msg, mavlink.MAVLink_unknown)


class _Inbox:
    """The peer's byte queue, as the file object pymavlink writes encoded frames to."""

    def __init__(self) -> None:
        self.chunks: deque[bytes] = deque()

    def write(self, data: bytes) -> None:
        self.chunks.append(bytes(data))


class MemoryLink:
    """One end of an in-memory MAVLink 2 link (lockstep co-simulation)."""

    def __init__(self, inbox: _Inbox, outbox: _Inbox, source_system: int, source_component: int) -> None:
        self._inbox = inbox
        self.mav = mavlink.MAVLink(outbox, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.rejected = 0

    def poll(self, max_messages: int = 256) -> list[Any]:
        """The messages of the queued byte chunks, each chunk taken whole until ``max_messages`` is reached
        (the last chunk may carry it past); bad frames count in ``rejected``."""
        out: list[Any] = []
        while self._inbox.chunks and len(out) < max_messages:
            for msg in parse_datagram(self.mav, self._inbox.chunks.popleft()):
                if is_valid_message(msg):
                    out.append(msg)
                else:
                    self.rejected += 1
        return out

    def close(self) -> None:
        """Drop what is queued for this end."""
        self._inbox.chunks.clear()


def memory_link_pair(
    a: tuple[int, int] = (GCS_SYSTEM_ID, GCS_COMPONENT_ID),
    b: tuple[int, int] = (VEHICLE_SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
) -> tuple[MemoryLink, MemoryLink]:
    """Two joined ends with (system id, component id) a and b: what one sends, the other polls."""
    to_a, to_b = _Inbox(), _Inbox()
    return MemoryLink(to_a, to_b, *a), MemoryLink(to_b, to_a, *b)


def enable_signing(link: Link, key: bytes, link_id: int = 0) -> None:
    """MAVLink 2 signing with a 32-byte secret key: outgoing frames signed, unsigned or wrongly signed
    incoming frames rejected (counted in ``link.rejected``). Same fields as mavutil's setup_signing."""
    if not isinstance(key, bytes) or len(key) != SIGNING_KEY_BYTES:
        raise ValueError(f"signing key must be {SIGNING_KEY_BYTES} bytes")
    signing = link.mav.signing
    signing.secret_key = key
    signing.sign_outgoing = True
    signing.allow_unsigned_callback = None
    signing.link_id = int(link_id)
    # the timestamp counts 10 us since 2015-01-01 (MAVLink 2 signing); the receiver rejects old ones
    signing.timestamp = max(signing.timestamp, int((time.time() - 1420070400) * 100_000))


def parse_signing_key(text: str) -> bytes:
    """A signing key given as 64 hexadecimal digits (user input: BadInputError if malformed)."""
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise BadInputError("MAVLink signing key: expected 64 hexadecimal digits") from None
    if len(key) != SIGNING_KEY_BYTES:
        raise BadInputError(f"MAVLink signing key: expected 64 hexadecimal digits, got {2 * len(key)}")
    return key
