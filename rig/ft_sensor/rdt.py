"""ATI Net F/T wire formats: the RDT request and record (UDP 49152) and the calibration exchange (TCP 49151).

All big-endian (network order), as the Net F/T manual (ATI 9620-05-NET FT) defines them:

- RDT request, 8 bytes ``!HHI``: header 0x1234, command, sample count (0 = stream until stopped).
- RDT record, 36 bytes ``!IIIiiiiii``: rdt_sequence, ft_sequence, status, Fx Fy Fz Tx Ty Tz in counts.
- Calibration: a 20-byte READCALINFO request (byte 0 = 1, the rest 0) answered by 24 bytes ``!HBBII6H``:
  header 0x1234, force units, torque units, counts per force, counts per torque, 6 scale factors.

Both sides (NetFtDriver and SimulatedNetFt) encode and decode through this module only. Decoders raise
RdtDecodeError (a ValueError) on anything malformed, never another exception type.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

RDT_PORT = 49152
CALIBRATION_PORT = 49151
HEADER = 0x1234

CMD_STOP_STREAMING = 0x0000
CMD_START_REALTIME = 0x0002
CMD_START_BUFFERED = 0x0003
CMD_SET_SOFTWARE_BIAS = 0x0042
COMMANDS = frozenset({CMD_STOP_STREAMING, CMD_START_REALTIME, CMD_START_BUFFERED, CMD_SET_SOFTWARE_BIAS})

READCALINFO = 1

REQUEST = struct.Struct("!HHI")
RECORD = struct.Struct("!IIIiiiiii")
CALIBRATION_REQUEST_SIZE = 20
CALIBRATION_RESPONSE = struct.Struct("!HBBII6H")

#: Net F/T unit codes -> SI factor (N, N m).
FORCE_UNITS = {1: 4.4482216152605, 2: 1.0, 3: 4448.2216152605, 4: 1000.0, 5: 9.80665, 6: 0.00980665}
TORQUE_UNITS = {1: 0.1129848290276167, 2: 1.3558179483314004, 3: 1.0, 4: 0.001, 5: 0.0980665, 6: 1000.0}
FORCE_N, TORQUE_NM = 2, 3

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
_INT32_MIN_FLOAT, _INT32_MAX_FLOAT = float(INT32_MIN), float(INT32_MAX)
_NO_TARE = (0.0,) * 6  # x - 0.0 is x for every float, -0.0 and NaN included


class RdtDecodeError(ValueError):
    """A datagram or response that is not a valid Net F/T message."""


@dataclass(frozen=True)
class RdtRequest:
    """A decoded RDT request: the command (one of COMMANDS) and its sample count (0 = until stopped)."""

    command: int
    sample_count: int = 0


class RdtRecord(NamedTuple):
    """One RDT record: sequence numbers, status word (0 = healthy) and the six readings in counts.

    A named tuple (immutable, fields by name): one is made per record on both sides, at the sensor rate."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]


@dataclass(frozen=True)
class Calibration:
    """The calibration answer: units and counts per unit (defaults: the Net F/T's N, N m and 1e6 counts)."""

    counts_per_force: int = 1_000_000
    counts_per_torque: int = 1_000_000
    force_units: int = FORCE_N
    torque_units: int = TORQUE_NM
    scale_factors: tuple[int, int, int, int, int, int] = (1, 1, 1, 1, 1, 1)

    def __post_init__(self) -> None:
        for name in ("counts_per_force", "counts_per_torque"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 0 < value <= 0xFFFFFFFF:
                raise ValueError(f"{name} must be an integer in 1..2^32-1, got {value!r}")
        if self.force_units not in FORCE_UNITS:
            raise ValueError(f"force_units: unknown Net F/T force unit code {self.force_units!r}")
        if self.torque_units not in TORQUE_UNITS:
            raise ValueError(f"torque_units: unknown Net F/T torque unit code {self.torque_units!r}")

    def si_per_count(self) -> NDArray[np.float64]:
        """Factor per axis from counts to N (forces) and N m (torques)."""
        return np.array(self.si_per_count_floats)

    @functools.cached_property
    def si_per_count_floats(self) -> tuple[float, float, float, float, float, float]:
        """:meth:`si_per_count` as Python floats (computed once: the record path runs at the sensor rate)."""
        force = FORCE_UNITS[self.force_units] / self.counts_per_force
        torque = TORQUE_UNITS[self.torque_units] / self.counts_per_torque
        return (force, force, force, torque, torque, torque)

    def to_si(self, counts: NDArray[np.float64] | tuple[int, ...]) -> NDArray[np.float64]:
        """Wrench [Fx, Fy, Fz, Tx, Ty, Tz] in N and N m from counts."""
        return np.asarray(counts, dtype=float) * self.si_per_count()

    def to_counts(self, wrench: NDArray[np.float64] | list[float]) -> tuple[int, int, int, int, int, int]:
        """Counts (rounded half to even, saturated to int32) of a wrench in N and N m: the sensor side of
        to_si. ValueError for a NaN."""
        values = wrench if isinstance(wrench, list) else np.asarray(wrench, dtype=float).tolist()
        if len(values) != 6:
            raise ValueError(f"wrench must have 6 entries, got {len(values)}")
        return tuple(_counts(values, _NO_TARE, self.si_per_count_floats))  # type: ignore[return-value]


def _counts(values: Iterable[float], tare: Iterable[float], si_per_count: Sequence[float]) -> list[int]:
    """Counts of ``values - tare`` in SI units: divided by the SI per count, rounded half to even, saturated
    to int32 (Calibration.to_counts's rule, with a zero tare, and RecordPacker's). ValueError for a NaN."""
    # The arithmetic in the comprehension (the interpreter's float operations, not operator's functions
    # called per element), the bounds compared as floats (exact: both are), float.__round__ called as a
    # method: a float compared with an int, and the builtin round() (which looks the method up), cost 2-3x.
    return [
        INT32_MAX
        if (q := (v - z) / c) >= _INT32_MAX_FLOAT
        else INT32_MIN
        if q <= _INT32_MIN_FLOAT
        else q.__round__()
        for v, z, c in zip(values, tare, si_per_count)  # noqa: B905 - zip's keyword alone costs ~a fifth
    ]


def encode_request(command: int, sample_count: int = 0) -> bytes:
    """The 8-byte RDT request the driver sends to the sensor; ValueError for an unknown command or a sample
    count outside uint32."""
    if command not in COMMANDS:
        raise ValueError(f"command: unknown RDT command {command:#06x}")
    if not 0 <= sample_count <= 0xFFFFFFFF:
        raise ValueError(f"sample_count must be in 0..2^32-1, got {sample_count}")
    return REQUEST.pack(HEADER, command, sample_count)


def decode_request(data: bytes) -> RdtRequest:
    """The request in a datagram the sensor received; RdtDecodeError for a wrong size, header or command."""
    if len(data) != REQUEST.size:
        raise RdtDecodeError(f"RDT request of {len(data)} bytes, expected {REQUEST.size}")
    header, command, sample_count = REQUEST.unpack(data)
    if header != HEADER:
        raise RdtDecodeError(f"RDT request header {header:#06x}, expected {HEADER:#06x}")
    if command not in COMMANDS:
        raise RdtDecodeError(f"unknown RDT command {command:#06x}")
    return RdtRequest(command, sample_count)


def encode_record(record: RdtRecord) -> bytes:
    """The 36-byte RDT record of ``record`` (the reference encoding; the sensor packs with RecordPacker)."""
    return RECORD.pack(record.rdt_sequence, record.ft_sequence, record.status, *record.counts)


class RecordPacker:
    """The sensor side of the record path on one preallocated buffer: a wrench less the software bias, to
    counts by ``calibration`` (:meth:`Calibration.to_counts`'s rule) and packed as :func:`encode_record`
    packs them, without the RdtRecord, the counts tuple and the bytes object made per record.

    :meth:`pack` overwrites and returns :attr:`buffer`: copy it (``bytes(...)``) to keep a record."""

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration
        self.buffer = bytearray(RECORD.size)
        self._si_per_count = calibration.si_per_count_floats
        self._pack_into = RECORD.pack_into

    def pack(
        self, rdt_sequence: int, ft_sequence: int, status: int, wrench: Iterable[float], tare: Iterable[float]
    ) -> bytearray:
        """The record of ``wrench - tare`` (6 each, N and N m). ValueError for a NaN."""
        counts = _counts(wrench, tare, self._si_per_count)
        if len(counts) != 6:
            raise ValueError(f"wrench must have 6 entries, got {len(counts)}")
        self._pack_into(self.buffer, 0, rdt_sequence, ft_sequence, status, *counts)
        return self.buffer


def decode_record(data: bytes | bytearray, size: int | None = None) -> RdtRecord:
    """The record in ``data``; ``size``: the datagram's length when ``data`` is a larger receive buffer
    (``socket.recv_into``), by default ``len(data)``."""
    fields = record_fields(data, size)
    return RdtRecord(fields[0], fields[1], fields[2], fields[3:])  # type: ignore[arg-type]


def record_fields(data: bytes | bytearray, size: int | None = None) -> tuple[int, ...]:
    """:func:`decode_record`'s 9 fields as they are on the wire (rdt_sequence, ft_sequence, status, then the
    six counts), without the RdtRecord: the driver's per-record path."""
    size = len(data) if size is None else size
    if size != RECORD.size or len(data) < size:
        raise RdtDecodeError(f"RDT record of {size} bytes, expected {RECORD.size}")
    return RECORD.unpack_from(data)


def encode_calibration_request() -> bytes:
    """The 20-byte READCALINFO request (byte 0 = 1, the rest 0) the driver sends over TCP."""
    return bytes([READCALINFO]) + bytes(CALIBRATION_REQUEST_SIZE - 1)


def is_calibration_request(data: bytes) -> bool:
    """Whether ``data`` is a READCALINFO request (the sensor's test before it answers)."""
    return len(data) == CALIBRATION_REQUEST_SIZE and data[0] == READCALINFO


def encode_calibration_response(calibration: Calibration) -> bytes:
    """The 24-byte READCALINFO response the sensor sends for ``calibration``."""
    c = calibration
    return CALIBRATION_RESPONSE.pack(
        HEADER, c.force_units, c.torque_units, c.counts_per_force, c.counts_per_torque, *c.scale_factors
    )


def decode_calibration_response(data: bytes) -> Calibration:
    """The Calibration in a READCALINFO response; RdtDecodeError for a wrong size or header, or units and
    counts the Calibration refuses."""
    if len(data) != CALIBRATION_RESPONSE.size:
        raise RdtDecodeError(
            f"calibration response of {len(data)} bytes, expected {CALIBRATION_RESPONSE.size}"
        )
    header, force_units, torque_units, per_force, per_torque, *scale = CALIBRATION_RESPONSE.unpack(data)
    if header != HEADER:
        raise RdtDecodeError(f"calibration header {header:#06x}, expected {HEADER:#06x}")
    try:
        return Calibration(per_force, per_torque, force_units, torque_units, tuple(scale))  # type: ignore[arg-type]
    except ValueError as exc:
        raise RdtDecodeError(f"calibration response: {exc}") from exc


def sequence_delta(new: int, last: int) -> int:
    """Signed distance from ``last`` to ``new`` on the 32-bit rdt_sequence circle (> 0: newer)."""
    delta = (new - last) & 0xFFFFFFFF
    return delta - (1 << 32) if delta >= (1 << 31) else delta
