"""rig.stewart.bus.InProcessBus: python-can's virtual-bus contract (delivery, copies, timestamps, filters,
shutdown), checked against python-can's VirtualBus itself where the two must agree."""

import threading
import time
import uuid

import can
import pytest
from can.interfaces.virtual import VirtualBus
from pydantic import TypeAdapter

from hil.safety.faults import FaultSchedule, FaultSpec
from hil.safety.inject import ImpairedCanBus
from rig.stewart.bus import InProcessBus
from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.interface import PlatformState
from rig.stewart.simulated import SimulatedStewartController


@pytest.fixture
def channel():
    return f"bus-test-{uuid.uuid4().hex}"


def _frames() -> list[can.Message]:
    """A mix of what python-can carries: standard and extended ids, empty, remote, error and FD frames."""
    return [
        can.Message(arbitration_id=0x100, data=[1, 2, 3], is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
        can.Message(is_error_frame=True, arbitration_id=0x20000080, data=bytes(8)),
        can.Message(arbitration_id=0x42, data=bytes(range(64)), is_fd=True, bitrate_switch=True),
    ]


def test_receivers_get_what_python_cans_virtual_bus_delivers(channel):
    # The same frames through a VirtualBus pair and an InProcessBus pair (timestamps preserved, so every
    # field is determined): each received frame equals VirtualBus's, field by field.
    pairs = {}
    for name, cls in (("virtual", VirtualBus), ("inprocess", InProcessBus)):
        pairs[name] = (cls(channel, preserve_timestamps=True), cls(channel, preserve_timestamps=True))
    try:
        received = {}
        for name, (tx, rx) in pairs.items():
            for i, frame in enumerate(_frames()):
                frame.timestamp = 100.0 + i
                tx.send(frame)
            received[name] = [rx.recv(timeout=0.0) for _ in _frames()]
            assert rx.recv(timeout=0.0) is None and tx.recv(timeout=0.0) is None  # not its own frames
        for ours, theirs in zip(received["inprocess"], received["virtual"], strict=True):
            assert ours.equals(theirs, timestamp_delta=0.0, check_channel=True, check_direction=True)
            assert ours.is_rx and ours.channel == channel and ours.timestamp == theirs.timestamp
    finally:
        for tx, rx in pairs.values():
            tx.shutdown()
            rx.shutdown()


def test_each_receiver_gets_its_own_copy_stamped_at_the_send(channel):
    sender, first, second = InProcessBus(channel), InProcessBus(channel), InProcessBus(channel)
    try:
        frame = can.Message(arbitration_id=0x10, data=[1, 2, 3, 4], is_extended_id=False, timestamp=5.0)
        before = time.time()
        sender.send(frame)
        after = time.time()
        frame.data[0] = 99  # the sender reuses its message: what was sent is unchanged
        a, b = first.recv(timeout=0.0), second.recv(timeout=0.0)
        a.data[1] = 77  # one receiver changes its copy: the other's is unchanged
        assert list(b.data) == [1, 2, 3, 4] and list(a.data) == [1, 77, 3, 4]
        assert a is not b and a.data is not b.data and a is not frame
        assert before <= a.timestamp == b.timestamp <= after  # the send time, not the frame's 5.0
        assert frame.timestamp == 5.0 and frame.channel is None  # the sender's message is not touched
    finally:
        for bus in (sender, first, second):
            bus.shutdown()


def test_own_messages_order_filters_and_channels(channel):
    loop = InProcessBus(channel, receive_own_messages=True)
    filtered = InProcessBus(channel, can_filters=[{"can_id": 0x200, "can_mask": 0x7F0, "extended": False}])
    elsewhere = InProcessBus(f"{channel}-other")
    try:
        for i in range(40):
            loop.send(can.Message(arbitration_id=0x1F8 + i, data=[i], is_extended_id=False))
        own = [loop.recv(timeout=0.0) for _ in range(40)]
        assert [m.data[0] for m in own] == list(range(40)) and not any(m.is_rx for m in own)
        # the filter passes ids 0x200-0x20F only: i = 8 .. 23, in order
        passed = []
        while (m := filtered.recv(timeout=0.0)) is not None:
            passed.append(m.arbitration_id)
        assert passed == [0x1F8 + i for i in range(8, 24)]
        assert elsewhere.recv(timeout=0.0) is None
    finally:
        for bus in (loop, filtered, elsewhere):
            bus.shutdown()


def test_blocking_recv_waits_for_a_frame_and_shutdown_ends_it(channel):
    tx, rx = InProcessBus(channel), InProcessBus(channel)
    sender = threading.Timer(0.02, lambda: tx.send(can.Message(arbitration_id=1, is_extended_id=False)))
    sender.start()
    try:
        assert rx.recv(timeout=5.0).arbitration_id == 1  # woken by the send, long before the timeout
        start = time.monotonic()
        assert rx.recv(timeout=0.05) is None
        assert time.monotonic() - start >= 0.04
        errors = []

        def blocked_reader() -> None:
            try:
                rx.recv(timeout=5.0)
            except can.CanOperationError as exc:
                errors.append(exc)

        reader = threading.Thread(target=blocked_reader)
        reader.start()
        time.sleep(0.02)
        rx.shutdown()  # wakes the reader: it finds the bus closed
        reader.join(timeout=5.0)
        assert not reader.is_alive() and len(errors) == 1
    finally:
        sender.cancel()
        tx.shutdown()
        rx.shutdown()
    with pytest.raises(can.CanOperationError):
        tx.send(can.Message(arbitration_id=1))
    with pytest.raises(can.CanOperationError):
        rx.recv(timeout=0.0)


def test_a_shut_down_bus_leaves_the_channel(channel):
    tx, gone, stays = InProcessBus(channel), InProcessBus(channel), InProcessBus(channel)
    gone.shutdown()
    tx.send(can.Message(arbitration_id=3, is_extended_id=False))
    assert stays.recv(timeout=0.0).arbitration_id == 3
    tx.shutdown()
    stays.shutdown()
    fresh_tx, fresh_rx = InProcessBus(channel), InProcessBus(channel)  # the channel name is free again
    fresh_tx.send(can.Message(arbitration_id=4, is_extended_id=False))
    assert fresh_rx.recv(timeout=0.0).arbitration_id == 4
    fresh_tx.shutdown()
    fresh_rx.shutdown()


def test_open_bus_gives_the_in_process_bus_and_the_platform_runs_on_it(channel):
    # the driver and the simulated controller over open_bus("inprocess"): the pose setpoint reaches the
    # controller and its feedback (within the DBC's resolution, 2e-5 m per leg) comes back
    from rig.stewart.geometry import DEFAULT_GEOMETRY, inverse_kinematics, pose_from_displacement

    driver = CanStewartPlatform(open_bus("inprocess", channel))
    controller = SimulatedStewartController(open_bus("inprocess", channel))
    assert isinstance(driver.bus, InProcessBus) and isinstance(controller.bus, InProcessBus)
    target = pose_from_displacement(DEFAULT_GEOMETRY, [0.01, -0.005, 0.01, 0.02, 0.0, -0.01])
    try:
        driver.enable()
        for _ in range(60):  # 1.8 s: the 0.05 s lag has settled
            driver.set_pose(target)
            driver.tick()
            controller.step(1 / 33)
        driver.poll()
        status = driver.read_status()
    finally:
        driver.close()
        controller.close()
    assert status.state == PlatformState.ENABLED and status.counter_gaps == 0
    assert status.leg_lengths == pytest.approx(inverse_kinematics(DEFAULT_GEOMETRY, target), abs=2e-5)


def test_the_fault_injector_wraps_the_in_process_bus(channel):
    # tests/hil/safety's feedback-loss case on this bus: feedback received at cycles 10..19 is lost, i.e. the
    # Status + 4 feedback frames of controller steps 9..18 (10 Status frames, 50 frames)
    schedule = FaultSchedule(
        [
            TypeAdapter(FaultSpec).validate_python(
                {"kind": "can_loss", "direction": "feedback", "start_s": 10 / 33, "end_s": 20 / 33}
            )
        ]
    )
    now_ns = [0]
    host = ImpairedCanBus(InProcessBus(channel), schedule, clock=lambda: now_ns[0])
    driver = CanStewartPlatform(host, clock=lambda: now_ns[0] / 1e9)
    controller = SimulatedStewartController(InProcessBus(channel))
    try:
        driver.enable()
        for k in range(25):
            now_ns[0] = round(k * 1e9 / 33)
            driver.tick()
            controller.step(1 / 33)
        status = driver.read_status()
    finally:
        driver.close()
        controller.close()
    assert status.counter_gaps == 10 and host.lost_rx == 50
    assert status.state == PlatformState.ENABLED


def test_python_can_finds_the_inprocess_interface_by_name(channel):
    """The package registers the bus as python-can interface "inprocess" (pyproject's can.interface entry
    point): can.Bus opens it by name, and two buses on one channel carry a frame from one to the other."""
    sender = can.Bus(interface="inprocess", channel=channel)
    receiver = can.Bus(interface="inprocess", channel=channel)
    try:
        assert isinstance(sender, InProcessBus) and isinstance(receiver, InProcessBus)
        sender.send(can.Message(arbitration_id=0x123, data=[7, 8], is_extended_id=False))
        got = receiver.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x07\x08"
        assert sender.recv(timeout=0.0) is None  # receive_own_messages is off by default, as on `virtual`
    finally:
        sender.shutdown()
        receiver.shutdown()
