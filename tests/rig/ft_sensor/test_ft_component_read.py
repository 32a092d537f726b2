"""FtSensorComponent's read of the twin's datagrams: as many as the twin sent, all of them anyway when
something else is on the driver's socket; another sender's datagram never reaches it."""

from __future__ import annotations

import socket

import numpy as np

from hil.system.components import FtSensorComponent
from rig.ft_sensor.rdt import RdtRecord, encode_record
from rig.world import World, valve_at_tcp

TICK_NS = 8_000_000


def _readings(component: FtSensorComponent, world: World, ticks: int, foreign_at: int | None) -> list[bytes]:
    """The component's wrench each tick (as bytes, to compare bit for bit); a datagram that is no record
    sent to the driver's socket just before tick ``foreign_at``, from the twin's own socket: the sensor's
    address, the only one the driver's connected socket takes."""
    out = []
    assert component.driver is not None
    for k in range(ticks):
        world.step(0.008)
        if k == foreign_at:
            component.sensor.udp.sendto(b"not an RDT record", component.driver.sock.getsockname())
        out.append(component.step(k * TICK_NS, {})["wrench"].tobytes())
    return out


def test_a_stray_datagram_does_not_delay_the_twin_s_record():
    # The reference is the same sensor (same seed, same world) with nothing else on the wire: the reading
    # of every tick must be its bits. Taking only as many datagrams as the twin sent would read the stray
    # one at tick 5 and the twin's record one tick late from then on.
    world_a, world_b = World(obj=valve_at_tcp(World())), World(obj=valve_at_tcp(World()))
    clean = FtSensorComponent(world_a, 125.0, "rdt", seed=3)
    disturbed = FtSensorComponent(world_b, 125.0, "rdt", seed=3)
    try:
        expected = _readings(clean, world_a, 12, None)
        got = _readings(disturbed, world_b, 12, 5)
        assert got == expected
        assert disturbed.driver is not None and clean.driver is not None
        assert disturbed.driver.stats().malformed == 1 and clean.driver.stats().malformed == 0
        assert disturbed.driver.stats().received == clean.driver.stats().received == 12
    finally:
        clean.close()
        disturbed.close()


def test_another_sender_s_datagram_is_not_received():
    # A 36-byte datagram that decodes as a record (rdt_sequence 1000, counts 10**6) from a socket on
    # 127.0.0.1 that is not the sensor: the driver's socket is connected to the sensor, so the kernel drops
    # it. Were it taken, the driver would count it received and its rdt_sequence would jump to 1000.
    world_a, world_b = World(obj=valve_at_tcp(World())), World(obj=valve_at_tcp(World()))
    clean = FtSensorComponent(world_a, 125.0, "rdt", seed=3)
    disturbed = FtSensorComponent(world_b, 125.0, "rdt", seed=3)
    try:
        assert disturbed.driver is not None and clean.driver is not None
        forged = encode_record(RdtRecord(1000, 1000, 0, (10**6,) * 6))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            stranger.bind(("127.0.0.1", 0))
            expected = _readings(clean, world_a, 6, None)
            got = []
            for k in range(6):
                world_b.step(0.008)
                if k == 3:
                    stranger.sendto(forged, disturbed.driver.sock.getsockname())
                got.append(disturbed.step(k * TICK_NS, {})["wrench"].tobytes())
        assert got == expected
        assert disturbed.driver.stats() == clean.driver.stats()
        assert disturbed.driver.stats().received == 6 and disturbed.driver.stats().malformed == 0
        assert disturbed.driver.latest is not None and disturbed.driver.latest.rdt_sequence == 6
        assert disturbed.driver.poll() == 0  # nothing left waiting either
    finally:
        clean.close()
        disturbed.close()


def test_each_tick_reads_the_record_the_twin_sent_that_tick():
    # The twin's record of tick k, decoded by hand: the driver's wrench is counts x SI per count
    # (rig.ft_sensor.rdt's RECORD layout, big-endian int32 counts after three uint32 words).
    world = World(obj=valve_at_tcp(World()))
    component = FtSensorComponent(world, 125.0, "rdt", seed=11)
    try:
        scale = np.array(component.sensor.calibration.si_per_count_floats)
        for k in range(6):
            world.step(0.008)
            wrench = component.step(k * TICK_NS, {})["wrench"]
            counts = np.frombuffer(bytes(component.sensor._packer.buffer), ">i4", 6, 12).astype(float)
            assert wrench.tobytes() == (counts * scale).tobytes()
            assert component.driver is not None
            assert component.driver.latest is not None and component.driver.latest.rdt_sequence == k + 1
    finally:
        component.close()
