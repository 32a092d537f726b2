"""The platform's CAN protocol (stewart.dbc), the driver and the simulated controller on a virtual bus."""

import uuid

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.geometry import DEFAULT_GEOMETRY as G
from rig.stewart.geometry import inverse_kinematics, pose_from_displacement
from rig.stewart.interface import PlatformFault, PlatformState
from rig.stewart.protocol import FrameReader, MalformedFrame, StewartCanCodec, checksum
from rig.stewart.simulated import SimulatedStewartController

CODEC = StewartCanCodec()
DT = 1.0 / 33.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def rig():
    channel = f"stewart-test-{uuid.uuid4().hex}"
    clock = FakeClock()
    driver = CanStewartPlatform(open_bus("virtual", channel), clock=clock)
    sim = SimulatedStewartController(open_bus("virtual", channel))
    yield driver, sim, clock
    driver.close()
    sim.close()


def run_cycles(driver, sim, clock, n: int) -> None:
    for _ in range(n):
        driver.tick()
        sim.step(DT)
        clock.t += DT
    driver.poll()


def test_pose_setpoint_bytes_by_hand():
    # X = 0.01 m / 1e-5 = 1000 = 0x03e8 (little endian e8 03), Y = -0.02 m -> -2000 = 0xf830, Z = 0.3 m / 2e-5
    # = 15000 = 0x3a98, counter 3; checksum = ~(sum of bytes 0-6 + 0x10 + 0x01) & 0xff.
    frame = CODEC.encode("PoseSetpointLinear", {"X": 0.01, "Y": -0.02, "Z": 0.3}, counter=3)
    assert frame.arbitration_id == 0x110
    body = bytes([0xE8, 0x03, 0x30, 0xF8, 0x98, 0x3A, 0x03])
    assert frame.data[:7] == body
    assert frame.data[7] == (~(sum(body) + 0x10 + 0x01)) & 0xFF == checksum(0x110, body)


@pytest.mark.parametrize(
    ("name", "signals", "resolution"),
    [
        ("Command", {"Enable": 1, "Stop": 0, "Mode": 1}, 0),
        ("PoseSetpointLinear", {"X": -0.0312345, "Y": 0.2, "Z": 0.61}, 1e-5),
        ("PoseSetpointAngular", {"Roll": 0.1234, "Pitch": -0.5, "Yaw": 3.0}, 0.5e-4),
        ("LegSetpointB", {"Leg4": 0.25, "Leg5": 0.33333, "Leg6": 1.2}, 1e-5),
        ("Status", {"State": 2, "Mode": 0, "SetpointClamped": 1, "Fault": 1}, 0),
        ("PoseFeedbackAngular", {"Roll": -0.01, "Pitch": 0.02, "Yaw": -0.03}, 0.5e-4),
    ],
)
def test_dbc_round_trip(name, signals, resolution):
    decoded = CODEC.decode(CODEC.encode(name, signals, counter=17))
    assert decoded.name == name and decoded.counter == 17 % 16
    for key, value in signals.items():
        assert decoded.signals[key] == pytest.approx(value, abs=resolution + 1e-12)


def test_codec_rejects_bad_frames_and_ignores_foreign_ones():
    good = CODEC.encode("Status", {"State": 1, "Mode": 0, "SetpointClamped": 0, "Fault": 0}, 5)
    flipped = bytearray(good.data)
    flipped[0] ^= 0x01
    with pytest.raises(MalformedFrame, match="checksum"):
        CODEC.decode(
            can.Message(arbitration_id=good.arbitration_id, data=bytes(flipped), is_extended_id=False)
        )
    with pytest.raises(MalformedFrame, match="bytes"):
        CODEC.decode(
            can.Message(arbitration_id=good.arbitration_id, data=good.data[:6], is_extended_id=False)
        )
    mode3 = bytearray(CODEC.encode("Command", {"Enable": 1, "Stop": 0, "Mode": 1}, 0).data)
    mode3[0] |= 0b1100  # Mode = 3: fits the 2-bit field, outside the DBC's [0|1]
    mode3[7] = checksum(0x100, bytes(mode3))
    with pytest.raises(MalformedFrame, match="Mode"):
        CODEC.decode(can.Message(arbitration_id=0x100, data=bytes(mode3), is_extended_id=False))
    assert CODEC.decode(can.Message(arbitration_id=0x7FF, data=b"\0" * 8, is_extended_id=False)) is None
    assert CODEC.decode(can.Message(arbitration_id=0x180, data=good.data, is_extended_id=True)) is None
    with pytest.raises(ValueError, match="PoseSetpointLinear"):
        CODEC.encode("PoseSetpointLinear", {"X": 1.0, "Y": 0.0, "Z": 0.3}, 0)  # beyond the int16 range


def test_frame_reader_joins_the_halves_of_a_value_with_the_same_counter_in_either_order():
    reader = FrameReader(CODEC)
    linear = {"X": 0.01, "Y": -0.02, "Z": 0.3}
    angular = {"Roll": 0.1, "Pitch": 0.0, "Yaw": -0.2}
    assert reader.read(CODEC.encode("PoseSetpointAngular", angular, 4)) is None  # second half first
    joined = reader.read(CODEC.encode("PoseSetpointLinear", linear, 4))
    assert joined.name == "PoseSetpoint" and joined.counter == 4
    # the bus quantises X, Y to 1e-5 m, Z to 2e-5 m and the angles to 1e-4 rad (DBC factors)
    assert joined.signals == pytest.approx({**linear, **angular}, abs=1e-4)
    # halves of different cycles are never joined: the newer half waits for its partner
    assert reader.read(CODEC.encode("LegFeedbackA", {"Leg1": 0.3, "Leg2": 0.3, "Leg3": 0.3}, 7)) is None
    assert reader.read(CODEC.encode("LegFeedbackB", {"Leg4": 0.3, "Leg5": 0.3, "Leg6": 0.3}, 8)) is None
    legs = reader.read(CODEC.encode("LegFeedbackA", {"Leg1": 0.31, "Leg2": 0.32, "Leg3": 0.33}, 8))
    assert legs.name == "LegFeedback"
    assert legs.signals == pytest.approx({"Leg1": 0.31, "Leg2": 0.32, "Leg3": 0.33, "Leg4": 0.3,
                                          "Leg5": 0.3, "Leg6": 0.3}, abs=1e-5)  # fmt: skip
    status = CODEC.encode("Status", {"State": 1, "Mode": 0, "SetpointClamped": 0, "Fault": 0}, 9)
    assert reader.read(status).name == "Status"  # single messages pass straight through
    assert reader.read(can.Message(arbitration_id=0x7FF, data=b"\0" * 8, is_extended_id=False)) is None
    assert reader.malformed_frames == 0
    zeros = can.Message(arbitration_id=status.arbitration_id, data=b"\0" * 8, is_extended_id=False)
    assert reader.read(zeros) is None  # bad checksum
    assert reader.malformed_frames == 1


def test_frame_reader_pairs_read_directly_equal_the_codecs_decode():
    # the reader reads a pair's halves by their message layout (not through StewartCanCodec.decode_values):
    # the joined values must be the codec's decode of the two frames, value for value; a malformed half is
    # counted and leaves the kept half in place; a pair's id in an extended or remote frame is not ours
    reader = FrameReader(CODEC)
    values = (0.3, 0.31, 0.32, 0.33, 0.34, 0.35, 0.011, -0.022, 0.305, 0.05, -0.04, 0.03)
    frames = CODEC.encode_frames(("LegFeedback", "PoseFeedback"), values, 11)
    expected = [CODEC.decode_values(f).values for f in frames]
    leg_a, leg_b, linear, angular = frames
    assert reader.read_values(leg_a) is None
    bad = can.Message(
        arbitration_id=leg_b.arbitration_id, data=bytes(leg_b.data[:7]) + b"\0", is_extended_id=False
    )
    short = can.Message(arbitration_id=leg_b.arbitration_id, data=bytes(leg_b.data[:6]), is_extended_id=False)
    extended = can.Message(arbitration_id=leg_b.arbitration_id, data=leg_b.data, is_extended_id=True)
    remote = can.Message(
        arbitration_id=leg_b.arbitration_id, is_remote_frame=True, is_extended_id=False, dlc=8
    )
    assert [reader.read_values(f) for f in (bad, short, extended, remote)] == [None] * 4
    assert reader.malformed_frames == 2
    legs = reader.read_values(leg_b)
    assert legs == ("LegFeedback", expected[0] + expected[1], 11)
    assert reader.read_values(angular) is None  # either order
    assert reader.read_values(linear) == ("PoseFeedback", expected[2] + expected[3], 11)


def test_encode_pair_splits_the_signals_over_the_two_messages():
    frames = CODEC.encode_pair("LegSetpoint", {f"Leg{i}": 0.3 + 0.01 * i for i in range(1, 7)}, 5)
    assert [CODEC.decode(f).name for f in frames] == ["LegSetpointA", "LegSetpointB"]
    second = CODEC.decode(frames[1]).signals
    assert second == pytest.approx({"Leg4": 0.34, "Leg5": 0.35, "Leg6": 0.36}, abs=1e-5)
    with pytest.raises(ValueError, match="no signal Yaw"):
        CODEC.encode_pair("PoseSetpoint", {"X": 0.0, "Y": 0.0, "Z": 0.3, "Roll": 0.0, "Pitch": 0.0}, 0)


OUR_IDS = [m.frame_id for m in CODEC.db.messages]


def _codec_refuses(frame: can.Message) -> int:
    """1 if the codec raises MalformedFrame for ``frame`` (the count a receiver must add), else 0."""
    try:
        CODEC.decode(frame)
    except MalformedFrame:
        return 1
    return 0


@settings(max_examples=300, deadline=None)
@given(
    arbitration_id=st.one_of(st.sampled_from(OUR_IDS), st.integers(0, 0x7FF)),
    data=st.binary(min_size=0, max_size=8),
    fix_checksum=st.booleans(),
)
def test_malformed_frames_never_raise_out_of_the_driver(arbitration_id, data, fix_checksum):
    if fix_checksum and len(data) == 8:  # random content with a valid checksum reaches the signal decoder
        data = data[:7] + bytes([checksum(arbitration_id, data)])
    frame = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    malformed = _codec_refuses(frame)
    driver = CanStewartPlatform(can.Bus(interface="virtual", channel=f"h-{uuid.uuid4().hex}"), codec=CODEC)
    try:
        driver.handle_frame(frame)
        assert driver.read_status().malformed_frames == malformed  # counted exactly when the codec refuses it
    finally:
        driver.close()


@pytest.fixture(scope="module")
def listening_controller():
    channel = f"fuzz-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    controller = SimulatedStewartController(can.Bus(interface="virtual", channel=channel), codec=CODEC)
    yield sender, controller
    sender.shutdown()
    controller.close()


@settings(max_examples=200, deadline=None)
@given(
    arbitration_id=st.sampled_from(OUR_IDS),
    data=st.binary(min_size=8, max_size=8),
    fix_checksum=st.booleans(),
)
def test_malformed_frames_never_raise_out_of_the_controller(
    listening_controller, arbitration_id, data, fix_checksum
):
    sender, controller = listening_controller
    if fix_checksum:
        data = data[:7] + bytes([checksum(arbitration_id, data)])
    frame = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    malformed = _codec_refuses(frame)
    before = controller.malformed_frames
    sender.send(frame)
    controller.step(DT)  # decodes it (or counts it malformed), moves, answers: must not raise
    assert controller.malformed_frames - before == malformed
    legs = controller.leg_lengths
    assert np.all(legs >= G.leg_min) and np.all(legs <= G.leg_max)


def test_simulated_platform_tracks_a_pose_over_can(rig):
    driver, sim, clock = rig
    target = pose_from_displacement(G, np.array([0.02, -0.01, 0.03, 0.05, 0.02, -0.08]))
    driver.enable()
    driver.set_pose(target)
    run_cycles(driver, sim, clock, 3)
    legs_before = driver.read_status().leg_lengths
    run_cycles(driver, sim, clock, 60)  # ~1.8 s: the lag (0.05 s) and the rate limit have settled
    status = driver.read_status()
    assert status.state == PlatformState.ENABLED and not status.stale
    assert status.counter_gaps == 0 and status.malformed_frames == 0
    assert not np.allclose(legs_before, status.leg_lengths)
    # Setpoints and feedback are quantised to 1e-5 m (x, y), 2e-5 m (z, legs) and 1e-4 rad.
    np.testing.assert_allclose(status.leg_lengths, inverse_kinematics(G, target), atol=2e-5)
    np.testing.assert_allclose(status.pose.position, target.position, atol=2e-5)
    np.testing.assert_allclose(status.pose.rpy(), target.rpy(), atol=1e-4)
    np.testing.assert_allclose(sim.pose.position, target.position, atol=2e-5)


def test_actuator_lag_and_rate_limit_by_hand(rig):
    driver, sim, clock = rig
    home = G.home_leg_lengths()
    small = home + np.array([0.001, 0, 0, 0, 0, 0])
    driver.enable()
    driver.set_leg_lengths(small)
    driver.tick()
    sim.step(DT)
    # A 1 mm step through the lag: moves (1 - exp(-dt / tau)) of the way in one cycle, towards the setpoint
    # as quantised on the bus (2e-5 m).
    target = round(small[0] / 2e-5) * 2e-5
    expected = home[0] + (1 - np.exp(-DT / 0.05)) * (target - home[0])
    assert sim.leg_lengths[0] == pytest.approx(expected, abs=1e-12)
    # A 0.1 m step: the lag asks for 0.046 m in one cycle, the 0.25 m/s rate limit allows 0.25 / 33.
    before = sim.leg_lengths
    driver.set_leg_lengths(np.full(6, 0.44))
    driver.tick()
    sim.step(DT)
    np.testing.assert_allclose(sim.leg_lengths - before, 0.25 * DT, rtol=1e-12)


def test_counter_gaps_are_counted_with_wraparound():
    driver = CanStewartPlatform(can.Bus(interface="virtual", channel=f"g-{uuid.uuid4().hex}"))
    status = {"State": 1, "Mode": 0, "SetpointClamped": 0, "Fault": 0}
    for counter in [13, 14, 15, 0, 1, 4, 5]:  # 15 -> 0 is no gap; 1 -> 4 misses two
        driver.handle_frame(CODEC.encode("Status", status, counter))
    assert driver.read_status().counter_gaps == 2
    driver.close()


def test_feedback_goes_stale_when_the_controller_is_silent(rig):
    driver, sim, clock = rig
    assert driver.read_status().stale  # nothing received yet
    run_cycles(driver, sim, clock, 2)
    assert not driver.read_status().stale
    clock.t += 0.2  # more than stale_after_s = 0.1 s with no Status (the last one was read at this clock)
    status = driver.read_status()
    assert status.stale and status.feedback_age_s == pytest.approx(0.2, abs=1e-9)


def test_watchdog_faults_when_the_host_stops_sending(rig):
    driver, sim, clock = rig
    driver.enable()
    run_cycles(driver, sim, clock, 2)
    for _ in range(10):  # 0.3 s of controller cycles with no Command > watchdog 0.25 s
        sim.step(DT)
    assert sim.state == PlatformState.FAULT and sim.fault == PlatformFault.SETPOINT_TIMEOUT
    driver.poll()
    assert driver.read_status().fault == PlatformFault.SETPOINT_TIMEOUT
    driver.disable()
    run_cycles(driver, sim, clock, 1)
    assert driver.read_status().state == PlatformState.DISABLED


def test_stop_latches_and_holds_the_legs(rig):
    driver, sim, clock = rig
    driver.enable()
    driver.set_leg_lengths(np.full(6, 0.40))
    run_cycles(driver, sim, clock, 2)
    driver.stop()
    run_cycles(driver, sim, clock, 1)
    held = sim.leg_lengths
    driver.enable()  # enable alone does not clear a stop
    run_cycles(driver, sim, clock, 10)
    assert driver.read_status().state == PlatformState.STOPPED
    np.testing.assert_allclose(sim.leg_lengths, held, atol=1e-6)  # the lag settles the last cycle's motion


def test_setpoints_outside_the_workspace_are_refused(rig):
    driver, _, _ = rig
    with pytest.raises(ValueError, match="leg"):
        driver.set_pose(pose_from_displacement(G, np.array([-0.05, -0.05, 0.05, *np.radians([-8, -8, -10])])))
    with pytest.raises(ValueError, match="stroke"):
        driver.set_leg_lengths(np.full(6, 0.5))


def test_threaded_mode_tracks_in_real_time():
    channel = f"stewart-rt-{uuid.uuid4().hex}"
    driver = CanStewartPlatform.open(channel=channel)
    sim = SimulatedStewartController(open_bus(channel=channel))
    target = pose_from_displacement(G, np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.0]))
    try:
        driver.enable()
        driver.set_pose(target)
        sim.start()
        driver.start()
        import time

        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            status = driver.read_status()
            if status.pose is not None and abs(status.pose.position[2] - target.position[2]) < 1e-4:
                break
            time.sleep(0.05)
        assert abs(driver.read_status().pose.position[2] - target.position[2]) < 1e-4
    finally:
        driver.close()
        sim.close()


def test_a_geometry_beyond_the_dbc_ranges_is_refused():
    # Three times the default: z up to 3 (0.30 + 0.05) = 1.05 m fits Z (1.3107 m), but legs up to 1.35 m
    # do not fit Leg (uint16 x 2e-5 m = 1.3107 m).
    bus = can.Bus(interface="virtual", channel=f"big-{uuid.uuid4().hex}")
    with pytest.raises(ValueError, match="geometry: Leg"):
        CanStewartPlatform(bus, G.scaled(3.0))
    bus.shutdown()
    CanStewartPlatform(can.Bus(interface="virtual", channel=f"ok-{uuid.uuid4().hex}"), G.scaled(2.0)).close()


def test_send_errors_are_counted_not_raised():
    class RefusingBus(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="refuse")

        def send(self, msg, timeout=None):
            raise can.CanOperationError("bus off")

        def _recv_internal(self, timeout):
            return None, False

    driver = CanStewartPlatform(RefusingBus())
    driver.enable()
    driver.set_leg_lengths(G.home_leg_lengths())
    driver.tick()  # Command + two setpoint frames, all refused
    assert driver.read_status().send_errors == 3
    driver.close()


def test_setpoint_leg_lengths_are_the_ik_of_the_pose_or_the_legs_given(rig):
    driver, sim, clock = rig
    assert driver.setpoint_leg_lengths is None
    target = pose_from_displacement(G, np.array([0.01, 0.02, -0.01, 0.03, -0.02, 0.05]))
    driver.set_pose_floats(tuple(target.position.tolist()), tuple(target.rotation.ravel().tolist()))
    # the norm of p + R P_i - B_i by numpy, independently of the geometry's float code
    expected = np.linalg.norm(
        target.position + G.platform_anchors @ target.rotation.T - G.base_anchors, axis=1
    )
    np.testing.assert_allclose(driver.setpoint_leg_lengths, expected, rtol=0, atol=1e-15)
    legs = np.full(6, 0.35)
    driver.set_leg_lengths(legs)
    assert driver.setpoint_leg_lengths.tolist() == legs.tolist()
    with pytest.raises(ValueError, match="finite"):
        driver.set_pose_floats((0.0, np.nan, 0.3), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))
    driver.enable()
    driver.set_pose(target)
    run_cycles(driver, sim, clock, 5)
    p, R = sim.pose_floats()
    assert list(p) == sim.pose.position.tolist() and list(R) == sim.pose.rotation.ravel().tolist()
