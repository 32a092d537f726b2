"""The 33 Hz cycle's fast paths against their references: the compiled core's batched payloads against
cantools' own encode (byte for byte), the memoised small messages against cantools, the core's actuators
and forward kinematics against the Python clamps and forward_kinematics_floats, and a whole driver +
controller exchange against a reference cycle written here on cantools and the Python float kinematics."""

import math
import random
import uuid

import cantools
import numpy as np
import pytest

from rig import vec3
from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.geometry import DEFAULT_GEOMETRY as G
from rig.stewart.geometry import (
    _compute_legs,
    forward_kinematics_floats,
    pose_from_displacement,
    rows_to_rpy,
    rpy_to_rows,
)
from rig.stewart.protocol import COUNTER_MODULO, PAIRS, StewartCanCodec, checksum
from rig.stewart.simulated import FK_TOLERANCE, SimulatedStewartController

CODEC = StewartCanCodec()
DT = 1.0 / 33.0


def _cantools_payload(name: str, values: dict[str, float], counter: int) -> bytes:
    """cantools' strict encode of ``values`` with the Counter; byte 7 the protocol's checksum."""
    message = CODEC.db.get_message_by_name(name)
    payload = bytearray(message.encode(dict(values, Counter=counter, Checksum=0), strict=True))
    payload[7] = checksum(message.frame_id, payload)
    return bytes(payload)


def _random_values(name: str, rng: random.Random) -> list[float]:
    """Values over each signal's whole DBC range, its ends included."""
    message = CODEC.db.get_message_by_name(name)
    signals = {s.name: s for s in message.signals}
    out = []
    for signal_name in CODEC.value_names(name):
        s, pick = signals[signal_name], rng.random()
        out.append(
            s.minimum if pick < 0.1 else s.maximum if pick < 0.2 else rng.uniform(s.minimum, s.maximum)
        )
    return out


@pytest.mark.parametrize("pairs", [("PoseSetpoint",), ("LegSetpoint",), ("LegFeedback", "PoseFeedback")])
def test_batched_payloads_equal_cantools_frames_byte_for_byte(pairs):
    # the core's payloads of a group of pairs (one call) against cantools' strict encode of each message
    rng = random.Random(len(pairs))
    messages = [m for pair in pairs for m in PAIRS[pair]]
    for i in range(300):
        counter = i % COUNTER_MODULO
        per_message = [_random_values(m, rng) for m in messages]
        frames = CODEC.encode_frames(pairs, [v for values in per_message for v in values], counter)
        assert [f.arbitration_id for f in frames] == [
            CODEC.db.get_message_by_name(m).frame_id for m in messages
        ]
        for frame, name, values in zip(frames, messages, per_message, strict=True):
            expected = _cantools_payload(
                name, dict(zip(CODEC.value_names(name), values, strict=True)), counter
            )
            assert bytes(frame.data) == expected and not frame.is_extended_id and frame.dlc == 8


def test_batched_payloads_round_half_to_even_as_cantools():
    # values whose scaled raw value is exactly k + 1/2 (checked in floating point): cantools rounds them half
    # to even (Python's round), and so must the core (nearbyint), e.g. X = 2.5e-5 m -> raw 2, not 3
    halves = []
    for k in range(-40, 40):
        for scale in (1e-5, 2e-5, 1e-4):
            value = (k + 0.5) * scale
            if value / scale == k + 0.5:
                halves.append((value, scale))
    assert len(halves) > 50
    rng = random.Random(5)
    for value, scale in halves:
        values = [0.0, 0.0, 0.3, 0.0, 0.0, 0.0]
        index = rng.choice([0, 1] if scale == 1e-5 else [2] if scale == 2e-5 else [3, 4, 5])
        values[index] = value
        if index == 2 and value < 0:
            continue  # Z is unsigned
        frames = CODEC.encode_frames(("PoseSetpoint",), values, 1)
        for frame, name, part in zip(frames, PAIRS["PoseSetpoint"], (values[:3], values[3:]), strict=True):
            expected = _cantools_payload(name, dict(zip(CODEC.value_names(name), part, strict=True)), 1)
            assert bytes(frame.data) == expected


def test_a_value_outside_the_range_or_nan_is_refused_as_cantools_refuses_it():
    # just beyond the X range (cantools' strict encode raises) and NaN: ValueError naming the message; the
    # batched call does not write a frame of the group
    names = CODEC.value_names("PoseSetpoint")
    good = [0.01, -0.02, 0.3, 0.1, 0.0, -0.2]
    beyond = list(good)
    beyond[0] = 0.32767 + 1e-3
    with pytest.raises(cantools.database.EncodeError):
        CODEC.db.get_message_by_name("PoseSetpointLinear").encode(
            dict(zip(names[:3], beyond[:3], strict=True), Counter=0, Checksum=0), strict=True
        )
    with pytest.raises(ValueError, match="PoseSetpointLinear"):
        CODEC.encode_pair_values("PoseSetpoint", beyond, 0)
    with pytest.raises(ValueError):
        CODEC.encode_pair_values("PoseSetpoint", [*good[:5], math.nan], 0)
    with pytest.raises(ValueError, match="6 values|values, expected"):
        CODEC.encode_pair_values("PoseSetpoint", good[:5], 0)


def test_small_messages_kept_payloads_equal_cantools_and_malformed_ones_are_refused_each_time():
    # Command and Status (a few value bits: their payloads are kept): every combination, twice (the second
    # from the codec's store), equals cantools' encode and decodes to its values
    codec = StewartCanCodec()
    for _ in range(2):
        for counter in range(COUNTER_MODULO):
            for values in [(e, s, m) for e in (0, 1) for s in (0, 1) for m in (0, 1)]:
                frame = codec.encode_values("Command", values, counter)
                signals = dict(zip(codec.value_names("Command"), values, strict=True))
                assert bytes(frame.data) == _cantools_payload("Command", signals, counter)
                assert codec.decode_values(frame) == ("Command", tuple(map(float, values)), counter)
    status = codec.encode_values("Status", (1, 0, 0, 0), 3)
    corrupted = bytearray(status.data)
    corrupted[0] ^= 0x04
    status.data = corrupted
    for _ in range(2):  # (a refused payload is not kept)
        with pytest.raises(ValueError, match="checksum"):
            codec.decode_values(status)


def _python_actuators(legs, targets, stuck, gain, max_step):
    """simulated._move_actuators before the core: Python's min/max per leg."""
    out = []
    for i, (length, target) in enumerate(zip(legs, targets, strict=True)):
        step = 0.0 if i in stuck else min(max(gain * (target - length), -max_step), max_step)
        out.append(min(max(length + step, G.leg_min), G.leg_max))
    return out


def test_the_cores_actuators_and_fk_equal_the_python_clamps_and_forward_kinematics():
    # targets beyond the stroke and far away (the clamps bind), stuck legs, and near targets; the legs are
    # Python's to the bit and the pose forward_kinematics_floats' from the same start
    rng = np.random.default_rng(11)
    kinematics = G.native_kinematics()
    legs = G.home_leg_lengths().tolist()
    p, R = vec3.pose_floats(G.home_pose())
    gain, max_step = 1.0 - math.exp(-DT / 0.05), G.leg_rate_max * DT
    for i in range(200):
        targets = rng.uniform(G.leg_min - 0.05, G.leg_max + 0.05, 6).tolist()
        if i % 3 == 0:
            targets = [length + 1e-4 * d for length, d in zip(legs, rng.standard_normal(6), strict=True)]
        stuck = {int(j) for j in rng.choice(6, size=int(rng.integers(0, 3)), replace=False)}
        expected = _python_actuators(legs, targets, stuck, gain, max_step)
        mask = sum(1 << j for j in stuck)
        status, moved = kinematics.actuate(
            legs, targets, mask, (gain, max_step, G.leg_min, G.leg_max), p, R, FK_TOLERANCE, 30
        )
        assert list(moved[:6]) == expected
        assert status == 0
        assert (moved[6:9], moved[9:18]) == forward_kinematics_floats(G, expected, p, R, tol=FK_TOLERANCE)
        legs, p, R = expected, tuple(moved[6:9]), tuple(moved[9:18])


def _expected(name: str, values: tuple[float, ...], counter: int) -> bytes:
    """cantools' payload of message ``name`` from its values in the codec's order."""
    return _cantools_payload(name, dict(zip(CODEC.value_names(name), values, strict=True)), counter)


def _cantools_values(frames: list) -> dict[str, float]:
    """cantools' decode of ``frames`` (scaled, no value tables), their signals merged."""
    out: dict[str, float] = {}
    for frame in frames:
        out.update(
            CODEC.db.get_message_by_frame_id(frame.arbitration_id).decode(
                bytes(frame.data), decode_choices=False
            )
        )
    return out


def _python_legs(p: tuple[float, ...], R: tuple[float, ...]) -> list[float]:
    return [length for _, _, length in _compute_legs(G._anchor_rows, p, R)]


def test_a_cycle_over_can_equals_the_reference_cycle_on_cantools_and_python_kinematics():
    # The driver and the controller on a bus for 60 cycles of random poses. Reference, written here: the
    # setpoint frames by cantools from the pose's rows_to_rpy, the controller's target as Python's legs of
    # the pose cantools decodes (quantised), clamped to the stroke, its actuators by Python's clamps, its
    # pose by forward_kinematics_floats, its feedback frames by cantools, the driver's feedback by cantools'
    # decode of them. The frames on the bus, the commanded legs and both ends' state must equal it exactly.
    channel = f"cycle-{uuid.uuid4().hex}"
    driver = CanStewartPlatform(open_bus("inprocess", channel), clock=lambda: 0.0)
    controller = SimulatedStewartController(open_bus("inprocess", channel))
    spy = open_bus("inprocess", channel)  # receives every frame of both ends
    rng = np.random.default_rng(4)
    legs = G.home_leg_lengths().tolist()
    p_ref, R_ref = vec3.pose_floats(G.home_pose())
    gain, max_step = 1.0 - math.exp(-DT / controller.time_constant_s), G.leg_rate_max * DT
    try:
        driver.enable()
        for cycle in range(60):
            p, R = vec3.pose_floats(
                pose_from_displacement(G, rng.uniform(0.8 * G.pose_min, 0.8 * G.pose_max))
            )
            driver.set_pose_floats(p, R)
            assert driver.setpoint_leg_lengths.tolist() == _python_legs(p, R)  # the commanded legs
            driver.send_cycle()
            controller.step(DT)
            driver.poll()
            frames = []
            while (frame := spy.recv(timeout=0.0)) is not None:
                frames.append(frame)
            assert len(frames) == 8  # Command, the setpoint pair; Status, the leg and pose feedback pairs
            counter = cycle % COUNTER_MODULO
            setpoint = (*p, *rows_to_rpy(R))
            assert bytes(frames[1].data) == _expected("PoseSetpointLinear", setpoint[:3], counter)
            assert bytes(frames[2].data) == _expected("PoseSetpointAngular", setpoint[3:], counter)
            s = _cantools_values(frames[1:3])
            p_set = (float(s["X"]), float(s["Y"]), float(s["Z"]))
            R_set = rpy_to_rows(float(s["Roll"]), float(s["Pitch"]), float(s["Yaw"]))
            targets = [min(max(length, G.leg_min), G.leg_max) for length in _python_legs(p_set, R_set)]
            legs = _python_actuators(legs, targets, set(), gain, max_step)
            p_ref, R_ref = forward_kinematics_floats(G, legs, p_ref, R_ref, tol=FK_TOLERANCE)
            assert controller.leg_lengths.tolist() == legs
            assert controller.pose_floats() == (p_ref, R_ref)
            measured = (*p_ref, *rows_to_rpy(R_ref))
            assert bytes(frames[4].data) == _expected("LegFeedbackA", tuple(legs[:3]), counter)
            assert bytes(frames[5].data) == _expected("LegFeedbackB", tuple(legs[3:]), counter)
            assert bytes(frames[6].data) == _expected("PoseFeedbackLinear", measured[:3], counter)
            assert bytes(frames[7].data) == _expected("PoseFeedbackAngular", measured[3:], counter)
            status, f = driver.read_status(), _cantools_values(frames[4:8])
            assert status.leg_lengths.tolist() == [float(f[f"Leg{i}"]) for i in range(1, 7)]
            assert status.pose.position.tolist() == [float(f["X"]), float(f["Y"]), float(f["Z"])]
            R_fb = rpy_to_rows(float(f["Roll"]), float(f["Pitch"]), float(f["Yaw"]))
            assert vec3.mat(status.pose.rotation) == R_fb
            assert status.counter == counter and status.counter_gaps == 0 and status.malformed_frames == 0
    finally:
        for end in (driver, controller):
            end.close()
        spy.shutdown()


def test_the_cores_legs_of_a_pose_by_rpy_equal_rpy_rows_and_the_python_legs():
    # the controller's target legs from the decoded [x, y, z, roll, pitch, yaw] (the core's cos, sin and
    # products) against rig.vec3.rpy_rows and geometry._compute_legs, bit for bit, beyond the workspace too
    rng = np.random.default_rng(8)
    kinematics = G.native_kinematics()
    for _ in range(300):
        x, y, z = rng.uniform(-0.1, 0.1, 3).tolist()
        pose = (x, y, 0.3 + z, *rng.uniform(-3.2, 3.2, 3).tolist())
        assert kinematics.pose_lengths(pose) == _python_legs(pose[:3], rpy_to_rows(*pose[3:]))
