"""FtSensorComponent's read of the twin's datagrams: as many as the twin sent, all of them anyway when
something else is on the driver's socket."""

from __future__ import annotations

import socket

import numpy as np

from hil.system.components import FtSensorComponent
from rig.world import World, valve_at_tcp

TICK_NS = 8_000_000


def _readings(component: FtSensorComponent, world: World, ticks: int, foreign_at: int | None) -> list[bytes]:
    """The component's wrench each tick (as bytes, to compare bit for bit); a datagram that is no record
    sent to the driver's socket just before tick ``foreign_at``."""
    out = []
    assert component.driver is not None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        for k in range(ticks):
            world.step(0.008)
            if k == foreign_at:
                stranger.sendto(b"not an RDT record", component.driver.sock.getsockname())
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
