"""NetFtDriver against SimulatedNetFt over UDP/TCP on 127.0.0.1 (ephemeral ports)."""

import socket
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from rig.ft_sensor.driver import NetFtDriver
from rig.ft_sensor.rdt import Calibration
from rig.ft_sensor.simulated import NOISE_BLOCK_RECORDS, SimulatedNetFt

LOAD = np.array([10.0, -5.0, 20.0, 0.5, -0.2, 0.1])
BIAS = np.array([1.5, -0.8, 3.2, 0.05, -0.03, 0.02])


@contextmanager
def pair(**kwargs: object) -> Iterator[tuple[SimulatedNetFt, NetFtDriver]]:
    """A stepped (thread-free) server and a driver given the calibration (no TCP exchange needed); both
    closed on leaving."""
    sim = SimulatedNetFt(**kwargs)
    try:
        driver = NetFtDriver("127.0.0.1", sim.port, calibration=sim.calibration)
        try:
            yield sim, driver
        finally:
            driver.close()
    finally:
        sim.close()


def test_reading_is_load_plus_bias_then_tared_by_the_bias_command():
    with pair(bias=BIAS, noise_std=0.0) as (sim, driver):
        sim.wrench = LOAD.copy()
        driver.start()
        sim.step(0.01)
        np.testing.assert_allclose(driver.read(), LOAD + BIAS, atol=1e-6)  # counts are 1e-6 N, N m
        driver.bias()
        sim.step(0.01)
        np.testing.assert_allclose(driver.read(), 0.0, atol=1e-6)
        sim.wrench = LOAD + np.array([0.0, 0.0, -2.0, 0.0, 0.0, 0.0])
        sim.step(0.01)
        np.testing.assert_allclose(driver.read(), [0, 0, -2.0, 0, 0, 0], atol=1e-6)


def test_drift_and_noise_statistics():
    drift = np.array([0.1, 0.0, -0.2, 0.0, 0.01, 0.0])  # N/s, N m/s
    with pair(rate_hz=500.0, bias=np.zeros(6), drift_per_s=drift, noise_std=0.0) as (sim, driver):
        driver.start()
        sim.step(0.002)
        first = driver.read_sample()
        sim.step(1.0)
        last = driver.read_sample()
        elapsed = (last.rdt_sequence - first.rdt_sequence) / 500.0  # records are 1/500 s apart
        np.testing.assert_allclose(last.wrench - first.wrench, drift * elapsed, atol=2e-6)
    std = np.array([0.05, 0.05, 0.05, 0.002, 0.002, 0.002])
    with pair(bias=np.zeros(6), noise_std=std, seed=3) as (sim, driver):
        driver.start()
        samples = []
        for _ in range(600):
            sim.step(1.0 / 500.0)
            samples.append(driver.read())
        # 600 samples: the sample std is within ~3 sigma = 3 / sqrt(2 * 600) = 9 % of the true one.
        np.testing.assert_allclose(np.std(samples, axis=0), std, rtol=0.12)


def test_stream_rate_is_at_least_the_arm_rate():
    with pair(rate_hz=500.0) as (sim, driver):
        driver.start()
        emitted = 0
        for _ in range(10):  # records at t = 0, 2, ..., 998 ms, read every 0.1 s
            emitted += sim.step(0.1)
            driver.poll()
        assert emitted == 500
        assert (driver.stats().received, driver.stats().lost) == (500, 0)
        with pytest.raises(ValueError, match="rate_hz"):
            SimulatedNetFt(rate_hz=100.0)


def test_loss_and_reordering_are_detected():
    with pair(drop_sequences={5, 6, 20}, delay_sequences={10}) as (sim, driver):
        driver.start()
        for _ in range(40):  # one record per step: the driver sees them one by one
            sim.step(1.0 / 500.0)
            driver.poll()
        stats = driver.stats()
        # 40 records: 3 dropped; record 10 comes after 11 -> counted lost at 11, then late (out of order).
        assert driver.read_sample().rdt_sequence == 40
        assert (stats.lost, stats.out_of_order, stats.received, stats.malformed) == (3, 1, 36, 0)


def test_malformed_requests_are_counted_and_streaming_goes_on():
    with pair() as (sim, driver):
        driver.start()
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        junk.sendto(b"\x12\x34\x00", ("127.0.0.1", sim.port))
        junk.sendto(b"\x43\x21\x00\x02\x00\x00\x00\x00", ("127.0.0.1", sim.port))
        junk.close()
        sim.step(0.01)
        assert sim.malformed_requests == 2
        driver.poll()
        assert driver.stats().received == 5  # 500 Hz for 10 ms: t = 0, 2, 4, 6, 8 ms
        driver.stop()
        sim.step(0.01)
        assert driver.poll() == 0


def test_finite_sample_count_stops_by_itself():
    with pair() as (sim, driver):
        driver._send(0x0002, 3)
        sim.step(0.1)
        assert driver.poll() == 3


def test_threaded_server_with_calibration_over_tcp():
    # 2e6 counts per lbf: the driver must read this over TCP and convert 1 lbf = 4.448 N.
    cal = Calibration(counts_per_force=2_000_000, counts_per_torque=1_000_000, force_units=1)
    sim = SimulatedNetFt(bias=np.zeros(6), noise_std=0.0, calibration=cal)
    sim.wrench = np.array([4.4482216152605, 0, 0, 0, 0, 0])
    sim.start()
    try:
        driver = NetFtDriver("127.0.0.1", sim.port, calibration_port=sim.calibration_port, timeout_s=2.0)
        assert driver.calibration == cal
        driver.start()
        sample = driver.wait_for_new(timeout_s=5.0)
        assert sample.wrench[0] == pytest.approx(4.4482216152605, abs=1e-5)
        driver.close()
    finally:
        sim.close()


def test_no_sensor_times_out():
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))  # a port with nobody streaming
    port = free.getsockname()[1]
    try:
        driver = NetFtDriver("127.0.0.1", port, calibration=Calibration(), timeout_s=0.05)
        driver.start()
        with pytest.raises(TimeoutError):
            driver.read()
        driver.close()
    finally:
        free.close()


def test_a_non_finite_load_is_flagged_in_the_status_word_not_raised():
    with pair(bias=np.zeros(6), noise_std=0.0) as (sim, driver):
        driver.start()
        sim.wrench = LOAD.copy()
        sim.step(0.002)
        sim.wrench = np.array([np.nan, 0, 0, 0, 0, 0])
        sim.step(0.002)
        sample = driver.read_sample()
        assert sample.status == 0x80000000
        np.testing.assert_allclose(sample.wrench, LOAD, atol=1e-6)  # the last good reading, flagged


def test_noise_is_one_draw_of_six_per_record_from_the_seeded_generator():
    # The sensor draws its noise ahead in blocks (NOISE_BLOCK_RECORDS records at once); the readings must
    # be those of one rng.normal(0, 1, 6) per record from default_rng(seed), computed here independently
    # with numpy (load + bias + noise * std), over more than one block, then quantised to the 1e-6 counts.
    std = np.array([0.05, 0.04, 0.03, 0.002, 0.001, 0.003])
    rng = np.random.default_rng(11)
    with pair(rate_hz=500.0, bias=BIAS, noise_std=std, seed=11) as (sim, driver):
        sim.wrench = LOAD.copy()
        driver.start()
        for k in range(NOISE_BLOCK_RECORDS + 40):
            sim.step(1.0 / 500.0)
            expected = LOAD + BIAS + rng.normal(0.0, 1.0, 6) * std
            counts = np.round(expected / 1e-6)  # numpy rounds half to even, as the sensor's round()
            np.testing.assert_array_equal(driver.read(), counts * 1e-6, err_msg=f"record {k}")


def test_a_new_generator_takes_effect_at_the_next_record():
    # The block drawn ahead belongs to the generator it came from: a generator set on the sensor (a new
    # seed) gives the next record's noise, as it did when the noise was drawn record by record.
    std = np.full(6, 0.01)
    with pair(rate_hz=500.0, bias=np.zeros(6), noise_std=std, seed=1) as (sim, driver):
        driver.start()
        sim.step(1.0 / 500.0)
        sim.rng = np.random.default_rng(4)
        sim.step(1.0 / 500.0)
        expected = np.round(np.random.default_rng(4).normal(0.0, 1.0, 6) * std / 1e-6) * 1e-6
        np.testing.assert_array_equal(driver.read(), expected)


def test_a_request_after_an_unreachable_one_is_still_sent():
    # The driver's socket is connected: Linux reports the ICMP "port unreachable" of the start request (no
    # sensor yet) on the next call. The sensor then comes up on that port; the bias request must reach it
    # (the 8-byte RDT request, big-endian: header 0x1234, command 0x0042, sample count 0).
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    driver = NetFtDriver("127.0.0.1", port, calibration=Calibration(), timeout_s=0.05)
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        driver.start()  # to nobody: answered by an ICMP error, pending on the socket (loopback: at once)
        sensor.bind(("127.0.0.1", port))
        sensor.settimeout(1.0)
        driver.bias()
        assert sensor.recv(64) == bytes.fromhex("1234" + "0042" + "00000000")
    finally:
        sensor.close()
        driver.close()
