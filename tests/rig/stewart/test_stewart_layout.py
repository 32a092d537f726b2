"""The codec's precomputed bit layouts (rig.stewart.protocol.MessageLayout) against cantools itself."""

import random

import cantools
import pytest

from rig.stewart.protocol import COUNTER_MODULO, MalformedFrame, MessageLayout, StewartCanCodec, checksum

Message = cantools.database.can.Message
CODEC = StewartCanCodec()
MESSAGES = CODEC.db.messages


def _random_values(message: cantools.database.can.Message, rng: random.Random) -> dict[str, float]:
    """Values over each signal's whole DBC range, its limits included."""
    values: dict[str, float] = {}
    for s in message.signals:
        pick = rng.random()
        if pick < 0.1:
            values[s.name] = s.minimum
        elif pick < 0.2:
            values[s.name] = s.maximum
        elif s.conversion.scale == 1:
            values[s.name] = rng.randint(int(s.minimum), int(s.maximum))
        else:
            values[s.name] = rng.uniform(s.minimum, s.maximum)
    return values


def test_every_message_of_the_dbc_has_a_layout():
    # the DBC's signals are all little-endian integers: none falls back to cantools' per-call path
    assert all(MessageLayout.of(m) is not None for m in MESSAGES)


def _cantools_payload(message: Message, values: dict[str, float], counter: int) -> bytes:
    """cantools' strict encode of the values with the Counter, byte 7 = the protocol's checksum."""
    payload = bytearray(message.encode(dict(values, Counter=counter, Checksum=0), strict=True))
    payload[7] = checksum(message.frame_id, payload)
    return bytes(payload)


def _values(message: cantools.database.can.Message, rng: random.Random) -> dict[str, float]:
    return {k: v for k, v in _random_values(message, rng).items() if k not in ("Counter", "Checksum")}


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_layout_writes_and_reads_bit_exactly_as_cantools(message):
    # the expected bytes and values are cantools' own encode (strict) and decode of the same values
    layout = MessageLayout.of(message)
    assert layout is not None
    rng = random.Random(message.frame_id)
    for i in range(300):
        values, counter = _values(message, rng), i % COUNTER_MODULO
        expected = _cantools_payload(message, values, counter)
        assert bytes(layout.write(values, counter)) == expected
        reference = message.decode(expected, decode_choices=False, scaling=True)
        signals, read_counter = layout.read(expected)
        assert read_counter == reference["Counter"] == counter
        assert signals == {k: float(v) for k, v in reference.items() if k not in ("Counter", "Checksum")}


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_layout_rejects_what_cantools_rejects(message):
    # just beyond each end of every signal's range (by 1e-3 of the range plus one step): cantools'
    # strict encode raises, and so does the layout
    layout = MessageLayout.of(message)
    assert layout is not None
    base = {s.name: s.minimum for s in message.signals if s.name not in ("Counter", "Checksum")}
    for s in message.signals:
        if s.name in ("Counter", "Checksum"):
            continue
        margin = 1e-3 * (s.maximum - s.minimum) + abs(s.conversion.scale)
        for value in (s.minimum - margin, s.maximum + margin):
            values = dict(base, **{s.name: value})
            with pytest.raises(cantools.database.EncodeError):
                message.encode(dict(values, Counter=0, Checksum=0), strict=True)
            with pytest.raises(cantools.database.EncodeError):
                layout.write(values, 0)
    with pytest.raises(cantools.database.EncodeError):
        layout.write(dict(base, NotASignal=0.0), 0)
    with pytest.raises(cantools.database.EncodeError):
        layout.write(base, COUNTER_MODULO)  # the Counter is 4 bits
    missing = dict(base)
    missing.pop(next(iter(base)))
    with pytest.raises(KeyError):
        layout.write(missing, 0)


def _one_message(counter: str) -> cantools.database.Message:
    """A one-signal DBC message M with the Checksum in byte 7 and the Counter signal ``counter``."""
    db = cantools.database.load_string(
        'VERSION ""\nBU_: A B\nBO_ 1 M: 8 A\n'
        ' SG_ V : 0|16@1+ (1,0) [0|65535] "" B\n'
        f' SG_ Counter : {counter} "" B\n'
        ' SG_ Checksum : 56|8@1+ (1,0) [0|255] "" B\n',
        database_format="dbc",
    )
    return db.get_message_by_name("M")


def test_a_message_without_the_protocols_framing_has_no_layout():
    # a DBC message whose Counter is not the low nibble of byte 6 (here: bits 40-43) goes through cantools
    assert MessageLayout.of(_one_message("40|4@1+ (1,0) [0|15]")) is None
    # nor one whose Counter range leaves out raw values (the layout does not check the framing's range)
    assert MessageLayout.of(_one_message("48|4@1+ (1,0) [0|9]")) is None
    # the same message with the protocol's framing has one
    assert MessageLayout.of(_one_message("48|4@1+ (1,0) [0|15]")) is not None


def test_codec_frames_equal_cantools_frames_with_counter_and_checksum():
    # the codec's frame = cantools' encode of the values with the counter, byte 7 = the checksum
    rng = random.Random(7)
    for message in MESSAGES:
        for counter in range(COUNTER_MODULO + 2):
            values = {
                k: v for k, v in _random_values(message, rng).items() if k not in ("Counter", "Checksum")
            }
            frame = CODEC.encode(message.name, values, counter)
            expected = bytearray(
                message.encode(dict(values, Counter=counter % COUNTER_MODULO, Checksum=0), strict=True)
            )
            expected[7] = checksum(message.frame_id, expected)
            assert frame.arbitration_id == message.frame_id
            assert bytes(frame.data) == bytes(expected)
            decoded = CODEC.decode(frame)
            assert decoded is not None and decoded.counter == counter % COUNTER_MODULO
            reference = message.decode(bytes(expected), decode_choices=False)
            assert decoded.signals == {
                k: float(v) for k, v in reference.items() if k not in ("Counter", "Checksum")
            }


def test_decode_rejects_a_value_outside_the_dbc_range():
    # Status.Mode is 2 bits (raw 0..3) but the DBC allows [0|1]: raw 3 decodes and is out of range
    message = CODEC.db.get_message_by_name("Status")
    payload = bytearray(8)
    payload[0] = 0x30  # Mode (bits 4-5) = 3
    payload[7] = checksum(message.frame_id, payload)
    import can

    with pytest.raises(MalformedFrame, match="Mode"):
        CODEC.decode(can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=False))


def test_codecs_share_one_parse_of_the_dbc_until_the_file_changes(tmp_path):
    """The DBC is parsed once per file version: two codecs of one file share the database; a rewritten file
    (a new modification time) is parsed again."""
    import os
    import shutil

    from rig.stewart.protocol import DBC_PATH, StewartCanCodec

    copy = tmp_path / "stewart.dbc"
    shutil.copy(DBC_PATH, copy)
    first, second = StewartCanCodec(copy), StewartCanCodec(copy)
    assert first.db is second.db
    stat = copy.stat()
    os.utime(copy, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    assert StewartCanCodec(copy).db is not first.db


def test_a_range_wider_than_the_bits_and_a_value_table_are_checked_as_cantools_does():
    # Wide's DBC range [0, 1000] exceeds its 8 bits: 300 is in range but does not fit (cantools raises);
    # Coded's value table admits 200 beyond its range [0, 100] (cantools encodes it) but not 150
    db = cantools.database.load_string(
        'VERSION ""\nBU_: A B\nBO_ 1 M: 8 A\n'
        ' SG_ Wide : 0|8@1+ (1,0) [0|1000] "" B\n'
        ' SG_ Coded : 8|8@1+ (1,0) [0|100] "" B\n'
        ' SG_ Counter : 48|4@1+ (1,0) [0|15] "" B\n'
        ' SG_ Checksum : 56|8@1+ (1,0) [0|255] "" B\n'
        'VAL_ 1 Coded 200 "Special" 7 "Seven" ;\n',
        database_format="dbc",
    )
    message = db.get_message_by_name("M")
    layout = MessageLayout.of(message)
    assert layout is not None
    with pytest.raises(OverflowError):
        message.encode({"Wide": 300, "Coded": 5, "Counter": 0, "Checksum": 0}, strict=True)
    with pytest.raises(cantools.database.EncodeError, match="Wide: raw 300 does not fit"):
        layout.write({"Wide": 300, "Coded": 5}, 0)
    payload = layout.write({"Wide": 3, "Coded": 200}, 0)
    expected = bytearray(message.encode({"Wide": 3, "Coded": 200, "Counter": 0, "Checksum": 0}, strict=True))
    assert payload[:7] == expected[:7] and payload[7] == checksum(1, expected)
    with pytest.raises(cantools.database.EncodeError, match="Coded value 150 outside"):
        layout.write({"Wide": 3, "Coded": 150}, 0)
    # decoding: Wide's raw values 0-255 all lie in [0, 1000], Coded's 101-255 do not (the 200 included: the
    # decode range check knows no value table)
    assert layout.read(layout.write({"Wide": 255, "Coded": 100}, 0))[0] == {"Wide": 255.0, "Coded": 100.0}
    with pytest.raises(MalformedFrame, match="Coded"):
        layout.read(payload)
