"""The per-record path on preallocated buffers (rig/ft_sensor/rdt.py RecordPacker and record_fields, the
driver's recv_into loop, the sensor's emitted datagrams) against the reference encoder and decoder."""

import socket

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.ft_sensor.driver import NetFtDriver
from rig.ft_sensor.rdt import (
    CMD_SET_SOFTWARE_BIAS,
    CMD_START_REALTIME,
    RECORD,
    Calibration,
    RdtDecodeError,
    RdtRecord,
    RecordPacker,
    decode_record,
    encode_record,
    encode_request,
    record_fields,
)
from rig.ft_sensor.simulated import NOISE_BLOCK_RECORDS, SimulatedNetFt

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
# N and N m at 1e6 counts per unit; lbf at 2e6 counts (a factor that is not a power of ten), N m at 5e5
CALIBRATIONS = (Calibration(), Calibration(2_000_000, 500_000, force_units=1, torque_units=3))
wrench_values = st.floats(allow_nan=False, allow_infinity=True, width=64) | st.sampled_from(
    [0.5e-6, 1.5e-6, 2.5e-6, -0.5e-6, -0.0, 2147.4836475, -2147.4836485, 1e300]
)


def reference_counts(wrench: np.ndarray, tare: np.ndarray, calibration: Calibration) -> tuple[int, ...]:
    """Counts computed independently with numpy: (w - tare) / (SI per count), np.rint (half to even), clipped
    to int32 (the Net F/T's saturation)."""
    with np.errstate(over="ignore"):  # 1e300 N: saturated
        q = (wrench - tare) / calibration.si_per_count()
    return tuple(int(c) for c in np.clip(np.rint(q), INT32_MIN, INT32_MAX))


@settings(max_examples=300, deadline=None)
@given(
    wrench=st.lists(wrench_values, min_size=6, max_size=6),
    tare=st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6),
    sequences=st.tuples(st.integers(0, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF)),
    calibration=st.sampled_from(CALIBRATIONS),
)
def test_packed_record_is_the_reference_encoders_bytes(wrench, tare, sequences, calibration):
    w, z = np.array(wrench), np.array(tare)
    rdt_sequence, ft_sequence, status = sequences
    packer = RecordPacker(calibration)
    packed = packer.pack(rdt_sequence, ft_sequence, status, wrench, tare)
    assert packed is packer.buffer and len(packed) == RECORD.size
    reference = encode_record(RdtRecord(rdt_sequence, ft_sequence, status, calibration.to_counts(w - z)))
    assert bytes(packed) == reference
    independent = encode_record(
        RdtRecord(rdt_sequence, ft_sequence, status, reference_counts(w, z, calibration))
    )
    assert bytes(packed) == independent


def test_counts_round_half_to_even_and_saturate():
    # One count per N and per N m: the counts are the values rounded half to even (by hand), saturated to
    # int32 (inf included); a NaN is refused by the packer as by to_counts.
    unit = Calibration(1, 1)
    values = [0.5, 1.5, 2.5, -0.5, -1.5, 2147483646.5]
    assert unit.to_counts(values) == (0, 2, 2, 0, -2, 2147483646)
    packer = RecordPacker(unit)
    assert record_fields(packer.pack(1, 2, 0, values, [0.0] * 6))[3:] == (0, 2, 2, 0, -2, 2147483646)
    extremes = [2147483647.0, 1e300, np.inf, -2147483648.0, -2147483648.5, -np.inf]
    assert unit.to_counts(extremes) == (INT32_MAX, INT32_MAX, INT32_MAX, INT32_MIN, INT32_MIN, INT32_MIN)
    tared = packer.pack(1, 2, 0, [10.0] * 6, [9.5, 8.5, 7.5, 0.0, 0.0, 0.0])  # 0.5, 1.5, 2.5 -> 0, 2, 2
    assert record_fields(tared)[3:] == (0, 2, 2, 10, 10, 10)
    with pytest.raises(ValueError):
        unit.to_counts([np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError):
        packer.pack(1, 2, 0, [np.nan, 0, 0, 0, 0, 0], [0.0] * 6)
    with pytest.raises(ValueError, match="6 entries"):
        packer.pack(1, 2, 0, [1.0] * 5, [0.0] * 6)


def test_record_fields_of_a_receive_buffer():
    record = RdtRecord(7, 8, 0x80000000, (1, -2, 3, -4, 5, INT32_MIN))
    data = encode_record(record)
    buffer = bytearray(100)
    buffer[:36] = data
    buffer[36:] = b"\xff" * 64  # what an earlier, longer datagram left behind
    assert decode_record(buffer, 36) == decode_record(data) == record
    assert record_fields(buffer, 36) == RECORD.unpack(data) == (7, 8, 0x80000000, 1, -2, 3, -4, 5, INT32_MIN)
    for size in (0, 35, 37, 100):
        with pytest.raises(RdtDecodeError):
            record_fields(buffer, size)
    with pytest.raises(RdtDecodeError):  # a size the buffer does not hold
        record_fields(data[:20], 36)


def test_driver_poll_takes_records_and_drops_short_and_long_datagrams():
    calibration = CALIBRATIONS[1]
    # the datagrams come from the address the driver talks to (its socket takes no other sender's)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    driver = NetFtDriver(*sender.getsockname(), calibration=calibration)
    try:
        address = driver.sock.getsockname()
        assert driver.poll() == 0  # nothing waiting
        first = RdtRecord(1, 11, 0, (2_000_000, -1, 0, 500_000, 7, -7))
        second = RdtRecord(2, 12, 0, (1, 2, 3, 4, 5, 6))
        datagrams = [
            encode_record(first),
            b"\x00" * 10,
            encode_record(first) + b"\x00" * 114,
            encode_record(second),
        ]
        for datagram in datagrams:  # loopback: each is queued when sendto returns
            sender.sendto(datagram, address)
        assert driver.poll() == 4
        stats = driver.stats()
        assert (stats.received, stats.malformed, stats.lost, stats.out_of_order) == (2, 2, 0, 0)
        latest = driver.latest
        assert (latest.rdt_sequence, latest.ft_sequence, latest.status) == (2, 12, 0)
        # counts times the calibration's SI per count, by hand: lbf = 4.4482216152605 N at 2e6 counts per
        # lbf, N m at 5e5 counts per N m
        force, torque = 4.4482216152605 / 2_000_000, 1.0 / 500_000
        np.testing.assert_array_equal(
            latest.wrench, [force, 2 * force, 3 * force, 4 * torque, 5 * torque, 6 * torque]
        )
        # the same datagrams through handle_datagram (the reference decoder, bytes): the same samples
        offline = NetFtDriver("127.0.0.1", 9, calibration=calibration)
        for datagram in datagrams:
            offline.handle_datagram(datagram)
        assert offline.stats() == stats
        np.testing.assert_array_equal(offline.latest.wrench, latest.wrench)
        offline.sock.close()
        assert driver.poll() == 0
    finally:
        sender.close()
        driver.sock.close()


def test_records_on_the_wire_are_the_reference_encoding():
    # A plain UDP client asks the simulated sensor to stream; every datagram must be encode_record of the
    # reading computed here with numpy - load + bias + drift t + noise std, the noise one standard_normal(6)
    # per record from default_rng(seed), t = round(k 1e9 / rate) ns - in counts by the reference to_counts,
    # over more than one noise block, and after a software bias (the last reading subtracted).
    load = np.array([10.0, -5.0, 20.0, 0.5, -0.2, 0.1])
    bias = np.array([1.5, -0.8, 3.2, 0.05, -0.03, 0.02])
    drift = np.array([0.1, 0.0, -0.2, 0.0, 0.01, 0.0])
    std = np.array([0.05, 0.04, 0.03, 0.002, 0.001, 0.003])
    rate = 500.0
    calibration = CALIBRATIONS[1]
    sensor = SimulatedNetFt(
        lambda t: load,
        rate_hz=rate,
        bias=bias,
        drift_per_s=drift,
        noise_std=std,
        calibration=calibration,
        seed=5,
    )
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(1.0)
    rng = np.random.default_rng(5)
    tare = raw = np.zeros(6)
    try:
        client.sendto(encode_request(CMD_START_REALTIME), ("127.0.0.1", sensor.port))
        for k in range(NOISE_BLOCK_RECORDS + 20):
            if k == NOISE_BLOCK_RECORDS:
                client.sendto(encode_request(CMD_SET_SOFTWARE_BIAS), ("127.0.0.1", sensor.port))
                tare = raw  # the sensor subtracts the reading of the record before
            assert sensor.step(1.0 / rate) == 1
            t = round(k * 1e9 / rate) * 1e-9
            raw = load + bias + drift * t + rng.standard_normal(6) * std
            expected = encode_record(RdtRecord(k + 1, k + 1, 0, calibration.to_counts(raw - tare)))
            assert client.recv(100) == expected, f"record {k}"
    finally:
        client.close()
        sensor.close()


def test_a_delayed_record_keeps_its_own_bytes():
    # The packer's buffer is overwritten by each record: a record held back (delay_sequences) must be sent
    # with its own bytes, after the one that follows it. Record n carries the load n - 1 plus the bias.
    sensor = SimulatedNetFt(rate_hz=500.0, noise_std=0.0, delay_sequences=[2])
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(1.0)
    try:
        client.sendto(encode_request(CMD_START_REALTIME), ("127.0.0.1", sensor.port))
        for k in range(3):
            sensor.wrench = np.full(6, float(k))
            sensor.step(1.0 / 500.0)
        received = [decode_record(client.recv(100)) for _ in range(3)]
        assert [r.rdt_sequence for r in received] == [1, 3, 2]
        for r in received:
            load = np.full(6, float(r.rdt_sequence - 1))
            assert r.counts == sensor.calibration.to_counts(load + sensor.bias_offset)
    finally:
        client.close()
        sensor.close()
