"""The platform's CAN messages: the DBC in this directory (cantools), the rolling counter and the checksum.

Every message carries a 4-bit rolling Counter (byte 6, low nibble) and a Checksum (byte 7):
(sum of bytes 0-6 + frame id low byte + frame id high byte) mod 256, XOR 0xFF. A setpoint or a feedback
value that spans two messages is taken only when both carry the same counter.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from operator import le, mul, truediv
from pathlib import Path
from typing import Any, NamedTuple

import can
import cantools
import numpy as np

from rig.native import StewartCanWriter
from rig.stewart.geometry import StewartGeometry, rows_to_rpy

DBC_PATH = Path(__file__).with_name("stewart.dbc")
COUNTER_MODULO = 16
#: The values that span two messages: value name -> its two messages, sent with one counter.
PAIRS: dict[str, tuple[str, str]] = {
    "PoseSetpoint": ("PoseSetpointLinear", "PoseSetpointAngular"),
    "LegSetpoint": ("LegSetpointA", "LegSetpointB"),
    "PoseFeedback": ("PoseFeedbackLinear", "PoseFeedbackAngular"),
    "LegFeedback": ("LegFeedbackA", "LegFeedbackB"),
}
#: The values of a pose (PoseSetpoint, PoseFeedback), in the order the codec takes and gives them.
POSE_SIGNALS = ("X", "Y", "Z", "Roll", "Pitch", "Yaw")
#: The values of six leg lengths (LegSetpoint, LegFeedback), in that order.
LEG_SIGNALS = ("Leg1", "Leg2", "Leg3", "Leg4", "Leg5", "Leg6")
_PAIR_ORDER = {"PoseSetpoint": POSE_SIGNALS, "PoseFeedback": POSE_SIGNALS, "LegSetpoint": LEG_SIGNALS,
               "LegFeedback": LEG_SIGNALS}  # fmt: skip
_FRAMING_SIGNALS = ("Counter", "Checksum")


class MalformedFrame(ValueError):
    """A frame with one of our ids that cannot be trusted (length, checksum, content)."""


def checksum(frame_id: int, payload: bytes) -> int:
    """The checksum of bytes 0-6 of ``payload`` for ``frame_id`` (byte 7 of every message)."""
    return ((sum(payload[:7]) + (frame_id & 0xFF) + ((frame_id >> 8) & 0xFF)) & 0xFF) ^ 0xFF


class DecodedFrame(NamedTuple):
    """A valid frame of the platform protocol: message name, physical signal values, rolling counter."""

    name: str
    signals: dict[str, float]
    counter: int


class DecodedValues(NamedTuple):
    """:class:`DecodedFrame` with the values as a tuple, in the order of the message's (or the pair's)
    signals (:meth:`StewartCanCodec.value_names`): the receive path's form (no dict per frame)."""

    name: str
    values: tuple[float, ...]
    counter: int


_decoded = DecodedValues._make  # (name, values, counter) -> DecodedValues: tuple.__new__, no Python frame


@dataclass(frozen=True)
class _SignalLayout:
    """One signal of a little-endian (Intel) message: where its raw bits sit in the payload read as a
    little-endian integer, cantools' scaling of it (identity, or raw * scale + offset) and its range."""

    name: str
    shift: int
    length: int
    signed: bool
    identity: bool  # cantools' IdentityConversion: raw = round(value), value = raw; else LinearConversion:
    scale: float  # raw = round((value - offset) / scale), value = raw * scale + offset
    offset: float
    choices: frozenset[int]
    minimum: float | None
    maximum: float | None
    encode_low: float  # cantools' strict range check: [min - |scale| 1e-6, max + |scale| 1e-6]
    encode_high: float
    decode_low: float  # this protocol's check of a received value: [min - 1e-9, max + 1e-9]
    decode_high: float


def _numeric_conversion(conversion: Any) -> Any:
    """The numeric conversion cantools applies to a signal's numbers: a NamedSignalConversion (value table)
    converts numbers as the plain conversion of its scale and offset, which cantools' factory makes."""
    return cantools.database.conversion.BaseConversion.factory(
        scale=conversion.scale, offset=conversion.offset, choices=None, is_float=conversion.is_float
    )


#: Where the protocol puts its framing in every message (module docstring): the Counter's low nibble of
#: byte 6, the Checksum byte 7, in 8-byte messages.
_COUNTER_LAYOUT = (48, 4)
_CHECKSUM_LAYOUT = (56, 8)
_MESSAGE_LENGTH = 8
#: A message whose value signals, all plain integers, take at most this many bits is "small"
#: (:attr:`MessageLayout.small`): at most 2^16 payloads per counter value, a few in practice.
_SMALL_VALUE_BITS = 16
#: How many payloads the codec keeps per direction (cleared when full: a bound, never reached in a run).
MEMO_SIZE = 1024


class MessageLayout:
    """The bit layout of one DBC message of this protocol, read from cantools' Message once, to write and read
    payloads without cantools' per-call bookkeeping (its encode validates and rebuilds dictionaries on every
    call: ~20 us a frame here, against ~2 us for the shifts).

    Bit-exact with ``message.encode(values, strict=True)`` and ``message.decode(data, decode_choices=False)``
    (tests/rig/stewart): the same arithmetic as cantools' IdentityConversion and LinearConversion, inlined,
    and the same strict range check. Only 8-byte messages of little-endian integer signals with those two
    scalings and the protocol's Counter and Checksum qualify (:meth:`of` returns None otherwise, and the codec
    uses cantools itself).

    Values go in and out as a tuple in the DBC's signal order (:attr:`value_names`; :meth:`write_values`,
    :meth:`read_values`), or as a dict by name (:meth:`write`, :meth:`read`). A message whose signals are
    whole bytes or 16-bit words in bytes 0-5, in the DBC's order, with byte 6 the Counter's alone
    (:attr:`packing`: the pose, leg and feedback messages) is packed and unpacked by one ``struct`` call:
    the same bits as the shifts (little-endian, two's complement)."""

    def __init__(self, message: Any, signals: tuple[_SignalLayout, ...]) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.signals = signals
        values = tuple(s for s in signals if s.name not in _FRAMING_SIGNALS)
        #: the signals a caller gives (:meth:`write_values`) and gets (:meth:`read_values`), in the DBC's
        #: order: all but Counter and Checksum
        self.value_names: tuple[str, ...] = tuple(s.name for s in values)
        #: the checksum's frame-id part: id low byte + id high byte
        self.id_sum = (self.frame_id & 0xFF) + ((self.frame_id >> 8) & 0xFF)
        # per value signal, the plain values the loops below use (no attribute look-ups per frame)
        self._write_plan = [
            (s.name, s.identity, s.scale, s.offset, s.encode_low, s.encode_high, not _range_fits(s))
            for s in values
        ]
        self._read_plan = [
            (s.identity, s.scale, s.offset, s.decode_low, s.decode_high, not _raws_in_range(s))
            for s in values
        ]
        # where the shifts find each value signal's bits: mask and shift to write; shift, mask, the sign bit
        # (2^length for an unsigned signal: never reached) and 2^length to read
        self._shifts = [((1 << s.length) - 1, s.shift) for s in values]
        self._fields = [
            (s.shift, (1 << s.length) - 1, 1 << (s.length - 1) if s.signed else 1 << s.length, 1 << s.length)
            for s in values
        ]
        # the cycle's path: a message of signals whose raw values always fit their bits and decode within
        # range, with no offsets and positive scales (every message of the DBC; an IdentityConversion taken
        # as scale 1.0), is written and read with map(): round(v / scale) is round((v - 0.0) / scale) and
        # round(v) (v / 1.0 == v), raw * scale is raw * scale + 0.0 (never -0.0 with scale > 0: the one
        # float that + 0.0 changes) and float(raw) (raw * 1.0, exact up to 2^53: signals of <= 52 bits)
        unit = [(1.0, 0.0) if s.identity else (s.scale, s.offset) for s in values]
        self._encode_plain = all(s.length <= 52 for s in values) and not any(p[-1] for p in self._write_plan)
        self.scaled = (
            self._encode_plain
            and not any(p[-1] for p in self._read_plan)
            and all(offset == 0.0 and scale > 0.0 for scale, offset in unit)
        )
        self.scales = tuple(scale for scale, _ in unit)
        self.lows = tuple(s.encode_low for s in values)
        self.highs = tuple(s.encode_high for s in values)
        #: the compiled core's plan of the value signals (rig.native.StewartCanWriter), None unless plain
        self.plan: list[tuple[float, float, float, float, int, int, bool]] | None = (
            [(s.scale, s.offset, s.encode_low, s.encode_high, s.shift, s.length, s.identity) for s in values]
            if self._encode_plain
            else None
        )
        self._by_name = {s.name: s for s in values}
        #: True for a message of few value bits, all plain integers (Command, Status): its payloads repeat
        #: cycle after cycle, so the codec keeps those it wrote and read (:class:`StewartCanCodec`)
        self.small = all(s.identity for s in values) and sum(s.length for s in values) <= _SMALL_VALUE_BITS
        #: the ``struct`` format of the whole payload (values, Counter byte, Checksum byte), or None
        self.packing: struct.Struct | None = _packing(values)

    def signal(self, name: str) -> _SignalLayout:
        """The layout of the signal ``name``."""
        return next(s for s in self.signals if s.name == name)

    @classmethod
    def of(cls, message: Any) -> MessageLayout | None:
        """The fast codec's layout of a DBC message, or None when the message does not fit it: a container
        or multiplexed message, another length, other Counter/Checksum framing, or a signal that is not a
        little-endian integer with an identity or linear conversion (cantools then codes it)."""
        if message.is_container or message.is_multiplexed() or message.length != _MESSAGE_LENGTH:
            return None
        framing = {  # plain unsigned integers whose DBC range admits every raw value (none is checked)
            s.name: (s.start, s.length)
            for s in message.signals
            if s.name in _FRAMING_SIGNALS
            and not s.is_signed
            and s.conversion.scale == 1
            and s.conversion.offset == 0
            and (s.minimum is None or s.minimum <= 0)
            and (s.maximum is None or s.maximum >= (1 << s.length) - 1)
        }
        if framing != {"Counter": _COUNTER_LAYOUT, "Checksum": _CHECKSUM_LAYOUT}:
            return None
        signals = []
        for s in message.signals:
            numeric = _numeric_conversion(s.conversion)
            identity = isinstance(numeric, cantools.database.conversion.IdentityConversion)
            linear = isinstance(numeric, cantools.database.conversion.LinearConversion)
            if s.byte_order != "little_endian" or numeric.is_float or not (identity or linear):
                return None
            minimum = -math.inf if s.minimum is None else s.minimum
            maximum = math.inf if s.maximum is None else s.maximum
            tolerance = abs(s.conversion.scale) * 1e-6
            signals.append(
                _SignalLayout(
                    s.name,
                    s.start,
                    s.length,
                    s.is_signed,
                    identity,
                    numeric.scale,
                    numeric.offset,
                    frozenset(s.conversion.choices or ()),
                    s.minimum,
                    s.maximum,
                    minimum - tolerance,
                    maximum + tolerance,
                    minimum - 1e-9,
                    maximum + 1e-9,
                )
            )
        return cls(message, tuple(signals))

    def raws(self, values: Sequence[float]) -> list[int]:
        """The raw values of physical ``values`` (:attr:`value_names`' order), as cantools' strict encode
        computes and checks them: EncodeError for a wrong count or an out-of-range value."""
        plan = self._write_plan
        if len(values) != len(plan):
            raise cantools.database.EncodeError(
                f"{self.name}: {len(values)} values, expected {len(plan)} ({', '.join(self.value_names)})"
            )
        if self.scaled and all(map(le, self.lows, values)) and all(map(le, values, self.highs)):
            return list(map(round, map(truediv, values, self.scales)))
        raws = []
        for value, (name, identity, scale, offset, low, high, may_not_fit) in zip(values, plan, strict=True):
            raw = round(value) if identity else round((value - offset) / scale)
            if may_not_fit or not low <= value <= high:  # (else the raw value fits: _range_fits)
                self._check_raw(name, value, raw)
            raws.append(raw)
        return raws

    def write_values(self, values: Sequence[float], counter: int) -> bytearray:
        """The payload of physical ``values`` (every signal but Counter and Checksum, in
        :attr:`value_names`' order) with the rolling ``counter`` (0-15) and the checksum; EncodeError as
        cantools' strict encode raises it (a wrong count or an out-of-range value)."""
        if not 0 <= counter < COUNTER_MODULO:
            raise cantools.database.EncodeError(f"{self.name}.Counter: {counter} not in [0, 15]")
        raws = self.raws(values)
        if self.packing is not None:
            payload = bytearray(self.packing.pack(*raws, counter, 0))
        else:
            data = counter << _COUNTER_LAYOUT[0]
            for raw, (mask, shift) in zip(raws, self._shifts, strict=True):
                data |= (raw & mask) << shift
            payload = bytearray(data.to_bytes(_MESSAGE_LENGTH, "little"))
        payload[7] = ((sum(payload) + self.id_sum) & 0xFF) ^ 0xFF  # checksum(): byte 7 is still 0
        return payload

    def write(self, values: dict[str, float], counter: int) -> bytearray:
        """:meth:`write_values` of the values by name; EncodeError for an unknown or out-of-range signal,
        KeyError naming a missing one."""
        if len(values) != len(self.value_names) or any(name not in values for name in self.value_names):
            self._check_names(values)
        return self.write_values([values[name] for name in self.value_names], counter)

    def _check_raw(self, name: str, value: float, raw: int) -> None:
        """cantools' strict encode checks of one signal: its value within the DBC range (widened by cantools'
        tolerance) or its raw value in the value table, and the raw value within the signal's bits."""
        s = self._by_name[name]
        if not s.encode_low <= value <= s.encode_high and raw not in s.choices:
            raise cantools.database.EncodeError(
                f"signal {name} value {value} outside its DBC range in message {self.name}"
            )
        least, most = _raw_limits(s)
        if not least <= raw <= most:
            raise cantools.database.EncodeError(f"{self.name}.{name}: raw {raw} does not fit")

    def _check_names(self, values: dict[str, float]) -> None:
        unknown = set(values) - set(self.value_names)
        if unknown:
            raise cantools.database.EncodeError(f"signals not in {self.name}: {unknown}")
        missing = set(self.value_names) - set(values)
        if missing:
            raise KeyError(", ".join(sorted(missing)))

    def read_values(self, data: bytes | bytearray) -> tuple[tuple[float, ...], int]:
        """The physical values (floats; cantools' decode, choices not decoded) of the signals but Counter and
        Checksum of a payload, in :attr:`value_names`' order, and its Counter. MalformedFrame if the payload
        is not 8 bytes, its checksum is wrong, or a value is outside the DBC's [min|max] (+-1e-9): the range
        is part of the contract."""
        if len(data) != _MESSAGE_LENGTH:
            raise MalformedFrame(f"{self.name}: {len(data)} bytes, expected {_MESSAGE_LENGTH}")
        if data[7] != ((sum(data) - data[7] + self.id_sum) & 0xFF) ^ 0xFF:  # checksum() of bytes 0-6
            raise MalformedFrame(f"{self.name}: bad checksum")
        if self.packing is not None:
            raws = self.packing.unpack(data)
            counter = raws[-2] & (COUNTER_MODULO - 1)  # (the Counter byte's high nibble is no signal's)
        else:
            bits = int.from_bytes(data, "little")
            fields = [(bits >> shift) & mask for shift, mask, _, _ in self._fields]
            # two's complement (sign = 2^length for an unsigned signal: never reached)
            raws = [
                raw - full if raw >= sign else raw
                for raw, (_, _, sign, full) in zip(fields, self._fields, strict=True)
            ]
            counter = (bits >> _COUNTER_LAYOUT[0]) & (COUNTER_MODULO - 1)
        # (the unpacked raws end with the Counter and Checksum bytes: map and zip stop before them)
        if self.scaled:
            return tuple(map(mul, raws, self.scales)), counter
        values = []
        for raw, (identity, scale, offset, low, high, may_be_outside) in zip(
            raws, self._read_plan, strict=False
        ):
            value = float(raw if identity else raw * scale + offset)
            if may_be_outside and not low <= value <= high:  # (else every raw value is: _raws_in_range)
                self._out_of_range(len(values), value)
            values.append(value)
        return tuple(values), counter

    def _out_of_range(self, index: int, value: float) -> None:
        s = self._by_name[self.value_names[index]]
        raise MalformedFrame(f"{self.name}.{s.name} = {value} outside [{s.minimum}, {s.maximum}]")

    def read(self, data: bytes | bytearray) -> tuple[dict[str, float], int]:
        """:meth:`read_values` by name: the values as a dict, and the Counter."""
        values, counter = self.read_values(data)
        return dict(zip(self.value_names, values, strict=True)), counter


_STRUCT_CODES = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h"}


def _packing(values: tuple[_SignalLayout, ...]) -> struct.Struct | None:
    """The ``struct`` format of a payload whose value signals are whole bytes or 16-bit words in bytes 0-5,
    in ascending order without overlap (then the DBC's order is the format's; byte 6 is then the Counter's
    alone, its high nibble no signal's): the values' codes, pad bytes for the gaps, "B" for the Counter
    byte and "B" for the Checksum; None for any other layout (the shifts write and read it)."""
    fmt, byte = "<", 0
    for s in values:
        code = _STRUCT_CODES.get((s.length, s.signed))
        if code is None or s.shift % 8 or s.shift < 8 * byte or s.shift + s.length > _COUNTER_LAYOUT[0]:
            return None
        fmt += "x" * (s.shift // 8 - byte) + code
        byte = (s.shift + s.length) // 8
    return struct.Struct(fmt + "x" * (6 - byte) + "BB")


def _raw_limits(s: _SignalLayout) -> tuple[int, int]:
    """The raw values a signal's bits hold."""
    return (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.signed else (0, (1 << s.length) - 1)


def _raw_of(s: _SignalLayout, value: float) -> int:
    return round(value) if s.identity else round((value - s.offset) / s.scale)


def _value_of(s: _SignalLayout, raw: int) -> float:
    return float(raw if s.identity else raw * s.scale + s.offset)


def _range_fits(s: _SignalLayout) -> bool:
    """True if every value of the signal's encode range has a raw value within its bits: the raw value is
    monotonic in the value, so the two ends of the range decide (cantools' arithmetic, as in write)."""
    least, most = _raw_limits(s)
    try:
        ends = (_raw_of(s, s.encode_low), _raw_of(s, s.encode_high))
    except (OverflowError, ValueError):  # an open range (no DBC minimum or maximum)
        return False
    return all(least <= raw <= most for raw in ends)


def _raws_in_range(s: _SignalLayout) -> bool:
    """True if every raw value of the signal's bits decodes within its DBC range (+-1e-9): the value is
    linear in the raw value, so the two extreme raw values decide (:meth:`MessageLayout.read`)."""
    return all(s.decode_low <= _value_of(s, raw) <= s.decode_high for raw in _raw_limits(s))


def load_dbc(path: Path) -> Any:
    """The cantools database of a DBC file, parsed once per file version (~22 ms a parse: the driver and the
    simulated controller of every run each make a codec). Read-only after loading: codecs share it."""
    return _load_dbc(str(path.resolve()), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _load_dbc(path: str, mtime_ns: int) -> Any:
    return cantools.database.load_file(path)


class StewartCanCodec:
    """Encodes and decodes the DBC's messages, with counter and checksum.

    The DBC is read once (cantools); each message's bit layout is taken from it then (:class:`MessageLayout`)
    and frames are written and read with it, so the 33 Hz cycle's eight frames do not go through cantools'
    per-call validation. Values are given and returned as tuples in the DBC's signal order
    (:meth:`value_names`; :meth:`encode_values`, :meth:`encode_pair_values`, :meth:`decode_values`: the
    cycle's calls) or as dicts by signal name (:meth:`encode`, :meth:`encode_pair`, :meth:`decode`)."""

    def __init__(self, dbc_path: Path = DBC_PATH) -> None:
        self.db = load_dbc(Path(dbc_path))
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._layouts = {m.name: MessageLayout.of(m) for m in self.db.messages}
        # the messages with a layout by id (the others decode through cantools)
        self._layouts_by_id = {
            layout.frame_id: layout for layout in self._layouts.values() if layout is not None
        }
        self._names = {
            m.name: tuple(s.name for s in m.signals if s.name not in _FRAMING_SIGNALS)
            for m in self.db.messages
        }
        for pair, (first, second) in PAIRS.items():
            self._names[pair] = self._names[first] + self._names[second]
        # per pair: its two messages and how many of its values the first carries
        self._pairs = {
            pair: (first, second, len(self._names[first])) for pair, (first, second) in PAIRS.items()
        }
        self._frame_ids = {m.name: m.frame_id for m in self.db.messages}
        # the payloads of small messages written and read (MessageLayout.small): (name, counter, *values) ->
        # payload, (frame id, payload) -> DecodedValues
        self._written: dict[tuple, bytes] = {}
        self._groups: dict[tuple[str, ...], tuple[StewartCanWriter | None, list]] = {}  # (encode_frames)
        self._read: dict[tuple[int, bytes], DecodedValues] = {}
        for pair, order in _PAIR_ORDER.items():  # (the values' order the driver and the controller use)
            if self._names[pair] != order:
                raise ValueError(f"dbc_path: {pair}'s signals are {self._names[pair]}, expected {order}")

    def value_names(self, name: str) -> tuple[str, ...]:
        """The signals of message ``name`` but Counter and Checksum, or of the two messages of the pair
        ``name`` (a key of PAIRS), in the order values are given and returned."""
        return self._names[name]

    def encode_values(self, name: str, values: Sequence[float], counter: int) -> can.Message:
        """A frame of message ``name`` from physical values (m, rad) in :meth:`value_names` order; ValueError
        if one is out of range or their count is wrong."""
        layout = self._layouts.get(name)
        counter %= COUNTER_MODULO
        if layout is not None and layout.small:  # (a payload written before: the same bytes again)
            key = (name, counter, *values)
            payload = self._written.get(key)
            if payload is None:
                payload = bytes(self._write(layout, name, values, counter))
                if len(self._written) >= MEMO_SIZE:
                    self._written.clear()
                self._written[key] = payload
        else:
            payload = self._write(layout, name, values, counter)
        # (positional, in can.Message's parameter order: timestamp, arbitration_id, is_extended_id,
        # is_remote_frame, is_error_frame, channel, dlc, data; half the cost of keywords; bytes are copied
        # into the frame's own bytearray)
        return can.Message(0.0, self._frame_ids[name], False, False, False, None, None, payload)

    def _write(
        self, layout: MessageLayout | None, name: str, values: Sequence[float], counter: int
    ) -> bytearray:
        try:
            if layout is not None:
                return layout.write_values(values, counter)
            return self._encode_with_cantools(name, values, counter)
        except (cantools.database.EncodeError, KeyError) as exc:
            raise ValueError(f"cannot encode {name} {values}: {exc}") from exc

    def _encode_with_cantools(self, name: str, values: Sequence[float], counter: int) -> bytearray:
        message = self.db.get_message_by_name(name)
        names = self._names[name]
        if len(values) != len(names):
            raise cantools.database.EncodeError(f"{name}: {len(values)} values, expected {len(names)}")
        signals = dict(zip(names, values, strict=True), Counter=counter % COUNTER_MODULO, Checksum=0)
        payload = bytearray(message.encode(signals, strict=True))
        payload[7] = checksum(message.frame_id, payload)
        return payload

    def encode(self, name: str, signals: dict[str, float], counter: int) -> can.Message:
        """A frame of message ``name`` from physical signal values (m, rad); ValueError if out of range."""
        names = self._names.get(name)
        if names is None:
            raise ValueError(f"cannot encode {name}: no such message")
        unknown = set(signals) - set(names)
        if unknown or len(signals) != len(names):
            missing = set(names) - set(signals)
            raise ValueError(
                f"cannot encode {name} {signals}: signals unknown {unknown or '{}'}, missing {missing}"
            )
        return self.encode_values(name, [signals[n] for n in names], counter)

    def encode_pair_values(self, pair: str, values: Sequence[float], counter: int) -> list[can.Message]:
        """The two frames of the two-message value ``pair`` (a key of PAIRS) from its physical values in
        :meth:`value_names` order (the first message's, then the second's), with one counter; ValueError if
        one is out of range or their count is wrong."""
        return self.encode_frames((pair,), values, counter)

    def encode_frames(
        self, names: tuple[str, ...], values: Sequence[float], counter: int
    ) -> list[can.Message]:
        """The frames of the messages or pairs ``names`` (a pair: its two messages) from their values one
        after the other (each in :meth:`value_names` order), with one counter; ValueError if a value is out of
        range or their count is wrong.

        The payloads of messages of plain signals (MessageLayout: the pose and leg messages) are written in
        one call of the compiled core (rig.native.StewartCanWriter: the same arithmetic, the same bytes); the
        others, or any with a value out of range, as :meth:`encode_values` writes them."""
        group = self._groups.get(names)
        if group is None:
            group = self._groups[names] = self._group(names)
        writer, messages = group
        counter %= COUNTER_MODULO
        if writer is not None:
            payloads = writer.write(values, counter)
            if payloads is not None:
                return [
                    can.Message(0.0, frame_id, False, False, False, None, None, payloads[at : at + 8])
                    for _, frame_id, at, _, _ in messages
                ]
        if len(values) != messages[-1][-1]:
            raise ValueError(f"cannot encode {names}: {len(values)} values, expected {messages[-1][-1]}")
        return [self.encode_values(name, values[start:stop], counter) for name, _, _, start, stop in messages]

    def _group(
        self, names: tuple[str, ...]
    ) -> tuple[StewartCanWriter | None, list[tuple[str, int, int, int, int]]]:
        """The messages of ``names`` (name, frame id, payload offset, values start, stop) and their writer
        (None unless every one has a layout of plain signals)."""
        expanded = [m for name in names for m in (PAIRS[name] if name in PAIRS else (name,))]
        messages, start = [], 0
        for i, name in enumerate(expanded):
            if name not in self._names:
                raise ValueError(f"cannot encode {name}: no such message")
            stop = start + len(self._names[name])
            messages.append((name, self._frame_ids[name], 8 * i, start, stop))
            start = stop
        layouts = [self._layouts[name] for name in expanded]
        if not all(layout is not None and layout.plan is not None for layout in layouts):
            return None, messages
        return StewartCanWriter([(layout.id_sum, layout.plan) for layout in layouts]), messages  # type: ignore[union-attr]

    def encode_pair(self, pair: str, signals: dict[str, float], counter: int) -> list[can.Message]:
        """The two frames of the two-message value ``pair`` (a key of PAIRS), each with its DBC signals out of
        ``signals``; ValueError if a signal is missing or out of range."""
        names = self._names[pair]
        missing = [n for n in names if n not in signals]
        if missing:
            raise ValueError(f"cannot encode {pair}: no signal {', '.join(missing)}")
        return self.encode_pair_values(pair, [signals[n] for n in names], counter)

    def decode_values(self, frame: can.Message) -> DecodedValues | None:
        """The frame decoded, its values in :meth:`value_names` order; None if it is not one of ours (other
        traffic on the bus is ignored).

        Raises MalformedFrame if it has one of our ids but the wrong length, a bad checksum, content that
        does not decode, or a signal outside its DBC range.
        """
        if frame.is_error_frame or frame.is_remote_frame or frame.is_extended_id:
            return None
        layout = self._layouts_by_id.get(frame.arbitration_id)
        if layout is None:
            message = self._by_id.get(frame.arbitration_id)
            return None if message is None else self._decode_with_cantools(message, bytes(frame.data))
        if layout.small:  # (a payload read before: the same values; a malformed one raises, never kept)
            key = (layout.frame_id, bytes(frame.data))
            decoded = self._read.get(key)
            if decoded is None:
                decoded = DecodedValues(layout.name, *layout.read_values(key[1]))
                if len(self._read) >= MEMO_SIZE:
                    self._read.clear()
                self._read[key] = decoded
            return decoded
        values, counter = layout.read_values(frame.data)
        return _decoded((layout.name, values, counter))

    def decode(self, frame: can.Message) -> DecodedFrame | None:
        """:meth:`decode_values` with the values by signal name."""
        decoded = self.decode_values(frame)
        return None if decoded is None else self.by_name(decoded)

    def by_name(self, decoded: DecodedValues) -> DecodedFrame:
        """``decoded`` with its values as a dict by signal name."""
        names = self._names[decoded.name]
        return DecodedFrame(decoded.name, dict(zip(names, decoded.values, strict=True)), decoded.counter)

    def _decode_with_cantools(self, message: Any, data: bytes) -> DecodedValues:
        if len(data) != message.length:
            raise MalformedFrame(f"{message.name}: {len(data)} bytes, expected {message.length}")
        if data[7] != checksum(message.frame_id, data):
            raise MalformedFrame(f"{message.name}: bad checksum")
        try:
            values = message.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:  # cantools raises several types on bad content
            raise MalformedFrame(f"{message.name}: {exc}") from exc
        for signal in message.signals:
            value = float(values[signal.name])
            low = -np.inf if signal.minimum is None else signal.minimum - 1e-9
            high = np.inf if signal.maximum is None else signal.maximum + 1e-9
            if not low <= value <= high:
                raise MalformedFrame(
                    f"{message.name}.{signal.name} = {value} outside [{signal.minimum}, {signal.maximum}]"
                )
        signals = tuple(float(values[name]) for name in self._names[message.name])
        return DecodedValues(message.name, signals, int(values["Counter"]))


def check_geometry_fits(codec: StewartCanCodec, geometry: StewartGeometry) -> None:
    """ValueError naming ``geometry`` if its workspace does not fit the DBC's signal ranges."""
    linear = {s.name: s for s in codec.db.get_message_by_name("PoseSetpointLinear").signals}
    angular = {s.name: s for s in codec.db.get_message_by_name("PoseSetpointAngular").signals}
    leg = codec.db.get_message_by_name("LegSetpointA").signals[0]
    home = geometry.home_height
    needs = [
        ("X", linear["X"], geometry.pose_min[0], geometry.pose_max[0]),
        ("Y", linear["Y"], geometry.pose_min[1], geometry.pose_max[1]),
        ("Z", linear["Z"], home + geometry.pose_min[2], home + geometry.pose_max[2]),
        ("Roll", angular["Roll"], geometry.pose_min[3], geometry.pose_max[3]),
        ("Pitch", angular["Pitch"], geometry.pose_min[4], geometry.pose_max[4]),
        ("Yaw", angular["Yaw"], geometry.pose_min[5], geometry.pose_max[5]),
        ("Leg", leg, geometry.leg_min, geometry.leg_max),
    ]
    for name, signal, low, high in needs:
        if low < signal.minimum or high > signal.maximum:
            raise ValueError(
                f"geometry: {name} range [{low:.4g}, {high:.4g}] exceeds the DBC signal's "
                f"[{signal.minimum}, {signal.maximum}]; scale the DBC or shrink the workspace"
            )


def pose_values(p: Sequence[float], R: Sequence[float]) -> tuple[float, ...]:
    """The values of a pose as floats (position 3-tuple, row-major rotation 9-tuple, rig.vec3), in
    :data:`POSE_SIGNALS` order: X, Y, Z (m) and Roll, Pitch, Yaw (rad)."""
    return (p[0], p[1], p[2], *rows_to_rpy(R))


def pending_frames(bus: can.BusABC, max_frames: int) -> Iterator[can.Message]:
    """The frames waiting on ``bus``, without blocking and at most ``max_frames`` (a flood cannot stall a
    cycle)."""
    for _ in range(max_frames):
        frame = bus.recv(timeout=0.0)
        if frame is None:
            return
        yield frame


class FrameReader:
    """One end's receive path: decodes frames, counts and drops malformed ones, joins two-message values.

    :meth:`read_values` gives each single message (Command, Status) as it comes, and a two-message value (a
    key of PAIRS) once both halves arrived with the same counter, in either order, as one frame named after
    the value with the values of both halves (:meth:`StewartCanCodec.value_names` of the pair);
    :meth:`read` the same by signal name.
    """

    def __init__(self, codec: StewartCanCodec) -> None:
        self.codec = codec
        self.malformed_frames = 0
        # per pair: its two slots, each the (values, counter) of a half kept so far
        self._halves: dict[str, list[tuple[tuple[float, ...], int] | None]] = {
            pair: [None, None] for pair in PAIRS
        }
        # per message of a pair: the pair, its slot (0, 1) and the pair's two slots
        self._half = {
            name: (pair, i, self._halves[pair])
            for pair, names in PAIRS.items()
            for i, name in enumerate(names)
        }
        # the same by frame id, with the reader of the message's payload, for the halves that
        # StewartCanCodec.decode_values reads with their layout's read_values alone (a layout, not small): the
        # cycle's six pair frames are read here without the codec's call and its DecodedValues per half
        layouts = codec._layouts_by_id  # (the codec's own table: one source for which id has which layout)
        self._half_by_id = {
            frame_id: (layout.read_values, *self._half[layout.name])
            for frame_id, layout in layouts.items()
            if layout.name in self._half and not layout.small
        }

    def read_values(self, frame: can.Message) -> DecodedValues | None:
        """What ``frame`` completes; None for foreign traffic, a first half, or a malformed frame (counted in
        ``malformed_frames``, never raised)."""
        half = self._half_by_id.get(frame.arbitration_id)
        try:
            if half is None or frame.is_error_frame or frame.is_remote_frame or frame.is_extended_id:
                decoded = self.codec.decode_values(frame)
                entry = None if decoded is None else self._half.get(decoded.name)
                if entry is None:
                    return decoded
                pair, index, halves = entry
                halves[index] = received = (decoded.values, decoded.counter)
            else:  # (StewartCanCodec.decode_values of this frame: its layout's read_values)
                read, pair, index, halves = half
                halves[index] = received = read(frame.data)
        except MalformedFrame:
            self.malformed_frames += 1
            return None
        first, second = halves
        if first is None or second is None or first[1] != second[1]:
            return None
        halves[0] = halves[1] = None
        return _decoded((pair, first[0] + second[0], received[1]))

    def read(self, frame: can.Message) -> DecodedFrame | None:
        """:meth:`read_values` with the values by signal name."""
        decoded = self.read_values(frame)
        return None if decoded is None else self.codec.by_name(decoded)
