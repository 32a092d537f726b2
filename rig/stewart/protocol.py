"""The platform's CAN messages: the DBC in this directory (cantools), the rolling counter and the checksum.

Every message carries a 4-bit rolling Counter (byte 6, low nibble) and a Checksum (byte 7):
(sum of bytes 0-6 + frame id low byte + frame id high byte) mod 256, XOR 0xFF. A setpoint or a feedback
value that spans two messages is taken only when both carry the same counter.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import can
import cantools
import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig import vec3
from rig.stewart.geometry import StewartGeometry, rows_to_rpy, rpy_to_rows

DBC_PATH = Path(__file__).with_name("stewart.dbc")
COUNTER_MODULO = 16
#: The values that span two messages: value name -> its two messages, sent with one counter.
PAIRS: dict[str, tuple[str, str]] = {
    "PoseSetpoint": ("PoseSetpointLinear", "PoseSetpointAngular"),
    "LegSetpoint": ("LegSetpointA", "LegSetpointB"),
    "PoseFeedback": ("PoseFeedbackLinear", "PoseFeedbackAngular"),
    "LegFeedback": ("LegFeedbackA", "LegFeedbackB"),
}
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


class MessageLayout:
    """The bit layout of one DBC message of this protocol, read from cantools' Message once, to write and read
    payloads without cantools' per-call bookkeeping (its encode validates and rebuilds dictionaries on every
    call: ~20 us a frame here, against ~2 us for the shifts).

    Bit-exact with ``message.encode(values, strict=True)`` and ``message.decode(data, decode_choices=False)``
    (tests/rig/stewart): the same arithmetic as cantools' IdentityConversion and LinearConversion, inlined,
    and the same strict range check. Only 8-byte messages of little-endian integer signals with those two
    scalings and the protocol's Counter and Checksum qualify (:meth:`of` returns None otherwise, and the codec
    uses cantools itself)."""

    def __init__(self, message: Any, signals: tuple[_SignalLayout, ...]) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.signals = signals
        values = tuple(s for s in signals if s.name not in _FRAMING_SIGNALS)
        #: the signals a caller gives (:meth:`write`) and gets (:meth:`read`): all but Counter and Checksum
        self.value_names = frozenset(s.name for s in values)
        # per value signal, the plain values the loops below use (no attribute look-ups per frame)
        self._write_plan = [
            (
                s.name,
                s.identity,
                s.scale,
                s.offset,
                s.encode_low,
                s.encode_high,
                (1 << s.length) - 1,
                s.shift,
                not _range_fits(s),
            )
            for s in values
        ]
        self._read_plan = [
            (
                s.name,
                s.identity,
                s.scale,
                s.offset,
                s.shift,
                (1 << s.length) - 1,
                1 << (s.length - 1) if s.signed else 1 << s.length,
                1 << s.length,
                s.decode_low,
                s.decode_high,
                not _raws_in_range(s),
            )
            for s in values
        ]
        self._by_name = {s.name: s for s in values}

    def signal(self, name: str) -> _SignalLayout:
        return next(s for s in self.signals if s.name == name)

    @classmethod
    def of(cls, message: Any) -> MessageLayout | None:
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

    def write(self, values: dict[str, float], counter: int) -> bytearray:
        """The payload of physical ``values`` (every signal but Counter and Checksum) with the rolling
        ``counter`` (0-15) and the checksum; EncodeError as cantools' strict encode raises it (an unknown or
        out-of-range signal), KeyError naming a missing one."""
        if len(values) != len(self._write_plan):  # (then a missing name is a KeyError in the loop)
            self._check_names(values)
        if not 0 <= counter < COUNTER_MODULO:
            raise cantools.database.EncodeError(f"{self.name}.Counter: {counter} not in [0, 15]")
        data = counter << _COUNTER_LAYOUT[0]
        for name, identity, scale, offset, low, high, mask, shift, may_not_fit in self._write_plan:
            try:
                value = values[name]
            except KeyError:
                self._check_names(values)
                raise
            raw = round(value) if identity else round((value - offset) / scale)
            if may_not_fit or not low <= value <= high:  # (else the raw value fits: _range_fits)
                self._check_raw(name, value, raw)
            data |= (raw & mask) << shift
        payload = bytearray(data.to_bytes(_MESSAGE_LENGTH, "little"))
        payload[7] = checksum(self.frame_id, payload)
        return payload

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
        unknown = set(values) - self.value_names
        if unknown:
            raise cantools.database.EncodeError(f"signals not in {self.name}: {unknown}")
        missing = self.value_names - set(values)
        if missing:
            raise KeyError(", ".join(sorted(missing)))

    def read(self, data: bytes | bytearray) -> tuple[dict[str, float], int]:
        """The physical values (floats; cantools' decode, choices not decoded) of the signals but Counter and
        Checksum of a payload, and its Counter. MalformedFrame if the payload is not 8 bytes, its checksum is
        wrong, or a value is outside the DBC's [min|max] (+-1e-9): the range is part of the contract."""
        if len(data) != _MESSAGE_LENGTH:
            raise MalformedFrame(f"{self.name}: {len(data)} bytes, expected {_MESSAGE_LENGTH}")
        if data[7] != checksum(self.frame_id, data):
            raise MalformedFrame(f"{self.name}: bad checksum")
        bits = int.from_bytes(data, "little")
        signals = {}
        for (
            name,
            identity,
            scale,
            offset,
            shift,
            mask,
            sign,
            full,
            low,
            high,
            may_be_outside,
        ) in self._read_plan:
            raw = (bits >> shift) & mask
            if raw >= sign:  # two's complement (never for an unsigned signal: sign = 2^length)
                raw -= full
            value = float(raw if identity else raw * scale + offset)
            if may_be_outside and not low <= value <= high:  # (else every raw value is: _raws_in_range)
                s = self.signal(name)
                raise MalformedFrame(f"{self.name}.{name} = {value} outside [{s.minimum}, {s.maximum}]")
            signals[name] = value
        return signals, (bits >> _COUNTER_LAYOUT[0]) & (COUNTER_MODULO - 1)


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
    per-call validation."""

    def __init__(self, dbc_path: Path = DBC_PATH) -> None:
        self.db = load_dbc(Path(dbc_path))
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._layouts = {m.name: MessageLayout.of(m) for m in self.db.messages}
        # the messages with a layout by id (the others decode through cantools)
        self._layouts_by_id = {
            layout.frame_id: layout for layout in self._layouts.values() if layout is not None
        }
        self._pair_signals = {
            pair: [
                (
                    name,
                    [
                        s.name
                        for s in self.db.get_message_by_name(name).signals
                        if s.name not in _FRAMING_SIGNALS
                    ],
                )
                for name in names
            ]
            for pair, names in PAIRS.items()
        }

    def encode(self, name: str, signals: dict[str, float], counter: int) -> can.Message:
        """A frame of message ``name`` from physical signal values (m, rad); ValueError if out of range."""
        layout = self._layouts.get(name)
        try:
            if layout is not None:
                frame_id = layout.frame_id
                payload = layout.write(signals, counter % COUNTER_MODULO)
            else:
                message = self.db.get_message_by_name(name)
                frame_id = message.frame_id
                values = dict(signals, Counter=counter % COUNTER_MODULO, Checksum=0)
                payload = bytearray(message.encode(values, strict=True))
                payload[7] = checksum(frame_id, payload)
        except (cantools.database.EncodeError, KeyError) as exc:
            raise ValueError(f"cannot encode {name} {signals}: {exc}") from exc
        # (positional, in can.Message's parameter order: timestamp, arbitration_id, is_extended_id,
        # is_remote_frame, is_error_frame, channel, dlc, data; half the cost of keywords)
        return can.Message(0.0, frame_id, False, False, False, None, None, payload)

    def encode_pair(self, pair: str, signals: dict[str, float], counter: int) -> list[can.Message]:
        """The two frames of the two-message value ``pair`` (a key of PAIRS), each with its DBC signals out of
        ``signals``; ValueError if a signal is missing or out of range."""
        frames = []
        for name, wanted in self._pair_signals[pair]:
            try:
                values = {n: signals[n] for n in wanted}
            except KeyError:
                missing = [n for n in wanted if n not in signals]
                raise ValueError(f"cannot encode {pair}: no signal {', '.join(missing)}") from None
            frames.append(self.encode(name, values, counter))
        return frames

    def decode(self, frame: can.Message) -> DecodedFrame | None:
        """The frame decoded; None if it is not one of ours (other traffic on the bus is ignored).

        Raises MalformedFrame if it has one of our ids but the wrong length, a bad checksum, content that
        does not decode, or a signal outside its DBC range.
        """
        layout = self._layouts_by_id.get(frame.arbitration_id)
        if frame.is_error_frame or frame.is_remote_frame or frame.is_extended_id:
            return None
        if layout is None:
            message = self._by_id.get(frame.arbitration_id)
            return None if message is None else self._decode_with_cantools(message, bytes(frame.data))
        signals, counter = layout.read(frame.data)
        return DecodedFrame(layout.name, signals, counter)

    def _decode_with_cantools(self, message: Any, data: bytes) -> DecodedFrame:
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
        signals = {k: float(v) for k, v in values.items() if k not in _FRAMING_SIGNALS}
        return DecodedFrame(message.name, signals, int(values["Counter"]))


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


def pose_signals(pose: Pose) -> dict[str, float]:
    """The signals of a pose (PoseSetpoint, PoseFeedback): X, Y, Z (m) and Roll, Pitch, Yaw (rad)."""
    return pose_signals_floats(vec3.vec(pose.position), vec3.mat(pose.rotation))


def pose_signals_floats(p: Sequence[float], R: Sequence[float]) -> dict[str, float]:
    """:func:`pose_signals` of a pose as floats (position 3-tuple, row-major rotation 9-tuple, rig.vec3)."""
    roll, pitch, yaw = rows_to_rpy(R)
    return {"X": p[0], "Y": p[1], "Z": p[2], "Roll": roll, "Pitch": pitch, "Yaw": yaw}


def pose_from_signals(signals: dict[str, float]) -> Pose:
    """The pose of a PoseSetpoint or PoseFeedback value (inverse of :func:`pose_signals`)."""
    return vec3.pose(*pose_floats_from_signals(signals))


def pose_floats_from_signals(signals: dict[str, float]) -> tuple[vec3.V3, vec3.M3]:
    """:func:`pose_from_signals` as floats: (position 3-tuple, row-major rotation 9-tuple)."""
    p = (signals["X"], signals["Y"], signals["Z"])
    return p, rpy_to_rows(signals["Roll"], signals["Pitch"], signals["Yaw"])


LEG_SIGNALS = ("Leg1", "Leg2", "Leg3", "Leg4", "Leg5", "Leg6")


def leg_signals(lengths: Sequence[float] | NDArray[np.float64]) -> dict[str, float]:
    """The signals of six leg lengths (LegSetpoint, LegFeedback): Leg1 ... Leg6 (m)."""
    return dict(zip(LEG_SIGNALS, map(float, lengths), strict=True))


def legs_from_signals(signals: dict[str, float]) -> NDArray[np.float64]:
    """The six leg lengths of a LegSetpoint or LegFeedback value (inverse of :func:`leg_signals`)."""
    return np.array(leg_floats_from_signals(signals))


def leg_floats_from_signals(signals: dict[str, float]) -> list[float]:
    """:func:`legs_from_signals` as floats."""
    return [signals[name] for name in LEG_SIGNALS]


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

    :meth:`read` gives each single message (Command, Status) as it comes, and a two-message value (a key of
    PAIRS) once both halves arrived with the same counter, in either order, as one frame named after the
    value with the signals of both halves.
    """

    def __init__(self, codec: StewartCanCodec) -> None:
        self.codec = codec
        self.malformed_frames = 0
        # per message of a pair: the pair, its slot (0, 1) and the pair's two slots (the halves kept so far)
        self._halves: dict[str, list[DecodedFrame | None]] = {pair: [None, None] for pair in PAIRS}
        self._half = {
            name: (pair, i, self._halves[pair])
            for pair, names in PAIRS.items()
            for i, name in enumerate(names)
        }

    def read(self, frame: can.Message) -> DecodedFrame | None:
        """What ``frame`` completes; None for foreign traffic, a first half, or a malformed frame (counted in
        ``malformed_frames``, never raised)."""
        try:
            decoded = self.codec.decode(frame)
        except MalformedFrame:
            self.malformed_frames += 1
            return None
        half = None if decoded is None else self._half.get(decoded.name)
        if half is None:
            return decoded
        pair, index, halves = half
        halves[index] = decoded
        first, second = halves
        if first is None or second is None or first.counter != second.counter:
            return None
        halves[0] = halves[1] = None
        return DecodedFrame(pair, {**first.signals, **second.signals}, decoded.counter)
