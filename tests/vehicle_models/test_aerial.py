"""AerialMavlinkVehicle: the NED <-> world boundary, lockstep co-simulation with the emulator, signing,
faults, and the real two-process link over 127.0.0.1 (hil mavsim in a child process)."""

import math
import time

import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from hil.errors import BadInputError, SafetyStop
from hil.frames import Pose
from hil.mavsim import MultirotorParams
from vehicle_models.aerial import (
    AerialMavlinkVehicle,
    ned_to_world,
    vector_ned_to_world,
    world_to_ned,
    yaw_of,
)
from vehicle_models.base import VehicleInputs, VehicleModel

DT = 1 / 33
CALM = MultirotorParams(gust_sigma_m_s=0.0)


def test_ned_world_round_trip():
    rng = np.random.default_rng(7)
    origin = np.array([0.3, -1.0, 0.5])
    for _ in range(50):
        p_ned = rng.normal(size=3)
        R_ned = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        pose = ned_to_world(p_ned, R_ned, origin)
        assert np.allclose(pose.rotation @ pose.rotation.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(pose.rotation) == pytest.approx(1.0)
        p_back, R_back = world_to_ned(pose, origin)
        assert np.allclose(p_back, p_ned, atol=1e-12)
        assert np.allclose(R_back, R_ned, atol=1e-12)


def test_ned_world_axes():
    # world = NWU: north -> +x, east -> -y, down -> -z; heading 0.3 rad east of north -> yaw -0.3 (z up)
    assert np.allclose(ned_to_world([1.0, 2.0, 3.0]).position, [1.0, -2.0, -3.0])
    assert np.allclose(vector_ned_to_world([0.0, 0.0, 9.81]), [0.0, 0.0, -9.81])  # gravity points down
    R_ned = Rotation.from_euler("z", 0.3).as_matrix()  # FRD body yawed 0.3 rad about NED down
    pose = ned_to_world(np.zeros(3), R_ned)
    assert yaw_of(pose.rotation) == pytest.approx(-0.3)
    # the body's forward axis: NED (cos 0.3, sin 0.3, 0) -> world (cos 0.3, -sin 0.3, 0)
    assert np.allclose(pose.rotation[:, 0], [math.cos(0.3), -math.sin(0.3), 0.0])


def lockstep(**kwargs) -> AerialMavlinkVehicle:
    kwargs.setdefault("params", CALM)
    return AerialMavlinkVehicle.lockstep(**kwargs)


def fly(vehicle: AerialMavlinkVehicle, seconds: float, inputs: VehicleInputs) -> list[np.ndarray]:
    return [vehicle.step(DT, inputs).pose.position.copy() for _ in range(round(seconds / DT))]


def test_lockstep_is_a_vehicle_and_follows_setpoints():
    vehicle = lockstep()
    assert isinstance(vehicle, VehicleModel)
    start = Pose.from_rpy(np.array([0.5, 0.2, 1.2]), [0.0, 0.0, 0.3])
    vehicle.reset(start)
    assert vehicle.mode_name == "OFFBOARD" and vehicle.armed and vehicle.link_ok
    assert np.allclose(vehicle.state.pose.position, start.position, atol=1e-3)
    target = Pose.from_rpy(np.array([0.8, -0.1, 1.4]), [0.0, 0.0, -0.2])
    fly(vehicle, 8.0, VehicleInputs(setpoint=target))
    state = vehicle.state
    assert np.allclose(state.pose.position, target.position, atol=5e-3)
    assert yaw_of(state.pose.rotation) == pytest.approx(-0.2, abs=1e-3)
    assert np.allclose(state.twist, 0.0, atol=5e-3)
    assert vehicle.link_ok and vehicle.emulator.counters.setpoints >= 8 * 33


def test_lockstep_is_deterministic_and_seeded():
    target = VehicleInputs(setpoint=Pose(np.array([0.2, 0.0, 1.0])))
    runs = []
    for seed in (3, 3, 4):
        vehicle = lockstep(params=MultirotorParams(gust_sigma_m_s=0.5), seed=seed)
        vehicle.reset(Pose(np.array([0.0, 0.0, 1.0])))
        runs.append(np.array(fly(vehicle, 1.0, target)))
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2], atol=1e-9)  # other gusts


CONVENTIONAL = MultirotorParams(
    gust_sigma_m_s=0.0,
    lateral_thrust_limit_n=0.0,  # untilted rotors: a side force is held by tilting the airframe
    position_gain_xy=3.0,
    velocity_gain_xy=12.0,
    velocity_integral_xy=20.0,
)


def disturbance_peak(params: MultirotorParams, axis: str, accel: float) -> float:
    """Peak displacement of the linearised closed loop under a step of acceleration ``accel`` (m/s^2).

    PX4's cascade on a double integrator: v_sp = K_p (x_sp - x), a = K_v (v_sp - v) + K_i int(v_sp - v);
    a step disturbance d gives X(s) = d (tau s + 1) / (s^3 (tau s + 1) + (K_v s + K_i)(s + K_p)), with the
    attitude lag tau on the horizontal axes of an airframe that must tilt (no lateral thrust) and none on
    z or on a side force within the tilted rotors' lateral thrust. Computed with scipy.signal,
    independently of the emulator's time stepping."""
    if axis == "z":
        kp, kv, ki, tau = params.position_gain_z, params.velocity_gain_z, params.velocity_integral_z, 0.0
    else:
        kp, kv, ki = params.position_gain_xy, params.velocity_gain_xy, params.velocity_integral_xy
        tau = params.attitude_tau_s if params.lateral_thrust_limit_n == 0.0 else 0.0
    den = np.polyadd(np.polymul([tau, 1.0], [1.0, 0.0, 0.0, 0.0]), np.polymul([kv, ki], [1.0, kp]))
    num = [accel * tau, accel] if tau > 0 else [accel]
    _, x = signal.impulse((num, den), T=np.linspace(0.0, 10.0, 10001))
    return float(np.max(np.abs(x)))


def hold_under_load(
    params: MultirotorParams, side: float, down: float, seconds: float = 10.0
) -> tuple[AerialMavlinkVehicle, np.ndarray]:
    """Hover at a trimmed (unloaded) start, then a step of arm force: ``side`` along the arm_base x, which
    the mount (yawed 90 deg) turns into the vehicle's +y (eq. (14)), and ``down`` (N). Offsets (m)."""
    mount = Pose.from_rpy(np.array([0.0, 0.0, -0.3]), [0.0, 0.0, math.pi / 2])
    vehicle = lockstep(params=params, arm_mount=mount)
    start = Pose(np.array([0.0, 0.0, 1.5]))
    vehicle.reset(start)
    vehicle.step(DT, VehicleInputs(setpoint=start))  # trimmed for no load
    load = VehicleInputs(setpoint=start, arm_wrench=np.array([side, 0.0, -down, 0.0, 0.0, 0.0]))
    return vehicle, np.array(fly(vehicle, seconds, load)) - start.position


@pytest.mark.parametrize(
    ("params", "side", "down", "axis", "expected"),
    [(CALM, 0.0, 120.0, 2, 0.0260), (CALM, 20.0, 0.0, 1, 0.0043), (CONVENTIONAL, 20.0, 0.0, 1, 0.0134)],
    ids=["down-120N", "side-20N", "side-20N-conventional"],
)
def test_a_step_of_arm_force_gives_the_designed_transient(
    params: MultirotorParams, side: float, down: float, axis: int, expected: float
):
    # Expected from the closed-loop design (disturbance_peak, airframe m = 30 kg): 120 N down = 4 m/s^2
    # -> 26.0 mm in z; 20 N sideways = 0.67 m/s^2 -> 4.3 mm along world y (the vehicle's +y at yaw 0)
    # with the tilted rotors' direct side force (the z gains), 13.4 mm for an airframe that must tilt
    # (softer gains, the attitude lag). The emulator's peaks are up to ~5 % lower: its hover-thrust
    # estimate (its loop gain) rises with the load during the transient. Steady state: zero (velocity
    # integrator + hover-thrust estimate).
    designed = disturbance_peak(params, "z" if axis == 2 else "xy", (down + side) / params.mass_kg)
    assert designed == pytest.approx(expected, abs=2e-4)
    _, offsets = hold_under_load(params, side, down)
    peak = np.abs(offsets).max(axis=0)
    assert 0.9 * designed < peak[axis] <= 1.02 * designed
    assert np.delete(peak, axis).max() < 1e-3  # the other axes: the tilt's small coupling only
    assert np.allclose(offsets[-1], 0.0, atol=1e-5)


@pytest.mark.parametrize("params", [CALM, CONVENTIONAL], ids=["tilted-rotors", "conventional"])
def test_holds_the_setpoint_under_the_arm_load_with_zero_steady_state_error(params: MultirotorParams):
    # 120 N down (the UR3 and its tool hanging) and 20 N sideways together. With the tilted rotors the
    # airframe stays level (roll 0) and the axes decouple: the peaks are the single-axis designs. An
    # airframe that must tilt rolls by phi to hold the side force; the load is body-fixed, so the roll
    # tilts the 120 N too, and the thrust balance along body y and z reduces to m g sin(phi) = 20:
    # phi = asin(20 / (m g)) = 0.0680 rad; the side load is then at most 20 + 120 sin(phi) = 28.2 N
    # (disturbance_peak: 18.9 mm), the bound used for the side peak.
    m, g, side, down = params.mass_kg, 9.81, 20.0, 120.0
    phi = 0.0 if params.lateral_thrust_limit_n >= side else math.asin(side / (m * g))
    bound_side = disturbance_peak(params, "xy", (side + down * math.sin(phi)) / m)
    vehicle, offsets = hold_under_load(params, side, down)
    peak = np.abs(offsets).max(axis=0)
    assert peak[1] <= 1.02 * bound_side and peak[2] <= 1.02 * disturbance_peak(params, "z", down / m)
    assert np.all(np.abs(offsets[round(5.0 / DT) :]) < 1e-3)  # from 5 s on, within 1 mm
    assert np.allclose(offsets[-1], 0.0, atol=1e-4)  # 10 s: converging to 0 (2e-5 m)
    assert vehicle.state.pose.rpy()[0] == pytest.approx(phi, abs=1e-4)
    # the hover-thrust estimate takes over the vertical load, m g + 120 cos(phi) - 20 sin(phi) (world z),
    # with its 2 s time constant: after 10 s within e^-5 = 0.7 % of the 118 N step (0.8 N), the
    # integrator holding the rest
    assert vehicle.emulator.hover_thrust == pytest.approx(
        m * g + down * math.cos(phi) - side * math.sin(phi), abs=0.01 * down
    )


def test_a_trimmed_start_carries_the_arm_without_a_transient():
    # the default lockstep start: the first step's load (the arm's weight) is trimmed, as after a take-off
    # with the arm on; the same 120 N then moves the vehicle by less than 0.1 mm (vs 26 mm as a step)
    vehicle = lockstep()
    start = Pose(np.array([0.0, 0.0, 1.5]))
    vehicle.reset(start)
    load = VehicleInputs(setpoint=start, arm_wrench=np.array([0.0, 0.0, -120.0, 0.0, 0.0, 0.0]))
    offsets = np.array(fly(vehicle, 3.0, load)) - start.position
    assert np.abs(offsets).max() < 1e-4


def test_signing_with_the_same_key_links_and_without_is_refused():
    key = bytes(range(32))
    vehicle = lockstep(signing_key=key)
    vehicle.reset(Pose(np.array([0.0, 0.0, 1.0])))
    fly(vehicle, 0.5, VehicleInputs())
    assert vehicle.link_ok and vehicle.link.rejected == 0
    # the vehicle signs and insists on signatures; an emulator without the key is not heard
    from hil.mavlink import enable_signing, memory_link_pair
    from hil.mavsim import MultirotorEmulator

    ours, theirs = memory_link_pair()
    enable_signing(ours, key)
    unsigned = AerialMavlinkVehicle(
        link=ours, emulator=MultirotorEmulator(theirs, CALM), connect_timeout_s=0.5
    )
    with pytest.raises(BadInputError, match="no HEARTBEAT"):
        unsigned.reset(Pose(np.array([0.0, 0.0, 1.0])))
    assert ours.rejected > 0


def test_leaving_offboard_is_a_fault_and_the_state_holds():
    vehicle = lockstep(raise_on_fault=False)
    vehicle.reset(Pose(np.array([0.0, 0.0, 1.0])))
    fly(vehicle, 0.5, VehicleInputs())
    held = vehicle.state.pose
    vehicle.emulator.step(1.0)  # no setpoints for 1 s > 0.5 s: the emulator falls back to HOLD
    state = vehicle.step(DT, VehicleInputs())
    assert not vehicle.link_ok
    assert "left OFFBOARD" in vehicle.fault and "HOLD" in vehicle.fault
    assert state.pose is held and np.array_equal(state.twist, np.zeros(6))
    strict = lockstep(raise_on_fault=True)
    strict.reset(Pose(np.array([0.0, 0.0, 1.0])))
    strict.emulator.step(1.0)
    with pytest.raises(SafetyStop, match="left OFFBOARD"):
        strict.step(DT, VehicleInputs())


def test_ardupilot_flavor_uses_guided():
    vehicle = lockstep(flavor="ardupilot")
    vehicle.reset(Pose(np.array([0.0, 0.0, 1.0])))
    assert vehicle.mode_name == "GUIDED"
    assert vehicle.emulator.mode == 4  # ArduCopter GUIDED


def test_bad_inputs():
    with pytest.raises(ValueError, match="link_timeout_s"):
        AerialMavlinkVehicle(link_timeout_s=0.0)
    with pytest.raises(BadInputError, match="connection"):
        AerialMavlinkVehicle("nonsense")
    vehicle = lockstep()
    with pytest.raises(RuntimeError, match="reset"):
        vehicle.step(DT, VehicleInputs())
    vehicle.reset(Pose(np.array([0.0, 0.0, 1.0])))
    with pytest.raises(ValueError, match="setpoint"):
        vehicle.step(DT, VehicleInputs(setpoint=Pose(np.array([np.nan, 0.0, 1.0]))))
    with pytest.raises(ValueError, match="arm_wrench"):
        vehicle.step(DT, VehicleInputs(arm_wrench=np.full(6, np.inf)))


def test_two_processes_follow_setpoints_and_a_killed_emulator_is_detected():
    """hil mavsim in a child process, the vehicle here, MAVLink 2 over 127.0.0.1 (ephemeral port)."""
    start = Pose(np.array([0.0, 0.0, 1.2]))
    vehicle = AerialMavlinkVehicle.with_emulator_process(
        start, seed=1, duration_s=20.0, connect_timeout_s=10.0
    )
    try:
        vehicle.reset(start)  # waits (bounded) for the child's heartbeat, acks and telemetry
        assert vehicle.mode_name == "OFFBOARD" and vehicle.armed
        target = Pose(np.array([0.15, -0.1, 1.3]))
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline:  # real time: the emulator runs on the wall clock
            state = vehicle.step(DT, VehicleInputs(setpoint=target))
            if np.linalg.norm(state.pose.position - target.position) < 0.02:
                break
            time.sleep(DT)
        assert np.linalg.norm(vehicle.state.pose.position - target.position) < 0.02
        assert vehicle.link_ok
        vehicle.process.kill()  # SIGKILL: no goodbye on the link
        killed = time.monotonic()
        detected = None
        while time.monotonic() < killed + 3.0:
            vehicle.step(DT, VehicleInputs(setpoint=target))
            if not vehicle.link_ok:
                detected = time.monotonic()
                break
            time.sleep(0.01)
        assert detected is not None, "the silent link was not detected"
        assert "silent" in vehicle.fault
        # the watchdog fires after 1 s of silence; the last message came at most one telemetry period
        # (30 ms) before the kill; the margin covers the loop period on a loaded machine
        assert detected - killed <= 1.0 + 0.3
    finally:
        vehicle.close()
    assert vehicle.process is None


def _malformed_datagrams(rng: np.random.Generator, good_frame: bytes) -> list[bytes]:
    """What a noisy or hostile link delivers: random bytes, a MAVLink 2 start byte followed by junk, a good
    frame cut short, the same frame with its CRC corrupted, and a header claiming an unknown message id."""
    bad_crc = bytearray(good_frame)
    bad_crc[-1] ^= 0xFF
    unknown_id = bytearray(good_frame)
    unknown_id[7:10] = (0xFFFFFE).to_bytes(3, "little")  # msgid 16777214: no such message
    return [
        rng.integers(0, 256, 64, dtype=np.uint8).tobytes(),
        b"\xfd" + rng.integers(0, 256, 40, dtype=np.uint8).tobytes(),
        good_frame[: len(good_frame) // 2],
        bytes(bad_crc),
        bytes(unknown_id),
        b"",
    ]


def test_malformed_frames_are_rejected_and_the_link_keeps_flying():
    """Garbage between the emulator's good frames: the parser drops it (counted in ``rejected``), the next
    good frames still arrive, and the vehicle keeps following its setpoint without a fault."""
    from pymavlink.dialects.v20 import common as mavlink

    vehicle = lockstep()
    vehicle.reset(Pose(np.array([0.0, 0.0, 1.0])))
    emulator_out = vehicle.emulator.link.mav.file  # the byte queue the vehicle's link reads
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = encoder.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(
        encoder
    )
    rng = np.random.default_rng(3)
    target = Pose(np.array([0.2, -0.1, 1.1]))
    for _ in range(round(4.0 / DT)):
        for datagram in _malformed_datagrams(rng, good):
            emulator_out.write(datagram)
        vehicle.step(DT, VehicleInputs(setpoint=target))
        assert vehicle.link_ok, vehicle.fault
    assert vehicle.link.rejected > 0
    assert np.linalg.norm(vehicle.state.pose.position - target.position) < 0.01


def test_malformed_datagrams_on_the_udp_socket_are_rejected_without_raising():
    """The same garbage as UDP datagrams to a listening SocketLink on 127.0.0.1: poll() returns only the good
    messages, counts the bad frames, and never raises."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink

    from hil.mavlink import SocketLink

    link = SocketLink("udpin:127.0.0.1:0", 255, 190)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        good = encoder.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
        frame = good.pack(encoder)
        rng = np.random.default_rng(4)
        address = ("127.0.0.1", link.local_port)
        sent_good = 0
        for _ in range(20):
            for datagram in _malformed_datagrams(rng, frame):
                sender.sendto(datagram, address)
            sender.sendto(frame, address)
            sent_good += 1
        received: list = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and len(received) < sent_good:  # bounded: loopback is fast
            received += link.poll()
            time.sleep(0.01)
        assert [m.get_type() for m in received].count("HEARTBEAT") == sent_good
        assert link.rejected > 0
    finally:
        sender.close()
        link.close()
