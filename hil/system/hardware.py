"""The hardware rig composition of `hil run` (rig.kind = "hardware"), the ros2_control way.

The same components and controllers as on the simulated rig (hil.system.build.compose_control_and_task:
estimator, arm controller, vehicle, platform loop, contact, planner, vehicle path, task, monitor, safety
supervisor), with the devices behind the same interfaces, connected to the addresses of [rig.hardware]; the
simulated world and the twins are absent, because the physical world is real:

    arm_state (125 Hz) reads the arm (rig.arm.interface.Arm: ur_rtde's RtdeArm) --joints--> arm, monitor,
        vehicle, safety;  arm (controller) --command--> arm_servo (125 Hz, same tick) --servoJ--> the arm
    ft (125 Hz): the Net F/T's RDT stream (NetFtDriver) --wrench--> arm, safety
    camera (30 Hz, offloaded to a worker: capture + detection, just under a frame period) --> estimator
    platform (33 Hz): motion cueing -> CanStewartPlatform over the [rig.hardware] CAN bus -> the real
        controller; its pose feedback is the platform's measured pose (arm_state.platform, the log's tree)
    gripper: activated and closed on the object before the run (the run starts grasped, as the simulated
        rig's does), then left holding (a Robotiq keeps its last request)

A hardware run is always paced by the wall clock (hil.system.run forces real time). Each device is connected
with a bounded timeout, in bring-up order (platform, arm, F/T sensor, gripper, camera); a device that cannot
be reached ends the build with one BadInputError line naming the device and its address (the CLI prints
``hil: error: ...`` and exits with 2), after closing every device already opened; nothing runs.

Before the run: the platform is driven to its start pose (as the simulated one is) and kept alive by a
33 Hz heartbeat until the engine's first platform tick (the controller's command watchdog); the arm must
already stand at the task's first contact (within START_TOLERANCE, the operator brings it there); the F/T
sensor is biased at the start pose (the mean reading at rest minus the tool's weight; a contact load present
at the start is taken as zero).

The test seam (HardwareOptions.arm): the arm device is made by a function of the start configuration; by
default it connects ur_rtde to rig.hardware.arm_host. ur_rtde needs a real UR controller (or URSim): there
is no RTDE server twin, so the tests stand the UR in with the arm interface's simulated implementation
(SimulatedArm free-running on the wall clock, tests/hil/system/test_system_hardware.py), not with a fake of
ur_rtde.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.engine import NS_PER_S, Component, System
from hil.errors import BadInputError
from hil.frames import Pose, compensate_ft, rotation_vector
from hil.safety.faults import FaultSchedule
from hil.scenario.models import HardwareAddresses, Scenario
from hil.system.build import (
    HIL_PLATFORM_GEOMETRY,
    PLATFORM_SETTLE_CYCLES,
    SERVO,
    RigInterfaces,
    SystemHandles,
    compose_control_and_task,
    disturbance_offset,
    start_configuration,
    start_tcp_in_world,
    task_side_camera_rig,
    task_trajectory,
)
from hil.system.components import CameraComponent
from rig._periodic import BackgroundLoop
from rig.arm.interface import Arm, ArmState, Vec
from rig.arm.model import ArmModel
from rig.camera.frames import CameraRig
from rig.stewart.cueing import MotionCueing
from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.interface import PlatformState
from rig.world import DEFAULT_ARM_MOUNT, NOMINAL_PLATFORM_POSE, FtLoad

DEFAULT_CONNECT_TIMEOUT_S = 2.0
"""Seconds each device is given to answer (connect, first feedback, activation)."""

START_TOLERANCE = (0.01, math.radians(5.0))
"""How far (m, rad) the arm's tcp may stand from the task's first contact at the start of a hardware run."""

GRIPPER_MOTION_TIMEOUT_S = 5.0
"""Seconds the gripper is given to activate and to close (motions, not answers: a Robotiq's activation
opens and closes the fingers fully)."""

FT_BIAS_RECORDS = 50
"""F/T records averaged for the start bias (0.1 s at the Net F/T's 500 Hz)."""


@dataclass(frozen=True)
class HardwareOptions:
    """Options of a hardware run that are not the scenario's.

    connect_timeout_s: per device (see DEFAULT_CONNECT_TIMEOUT_S).
    arm: the seam for the arm device: ``arm(q_start) -> Arm`` (connected), called with the configuration
        the run starts from (the first contact seen from the platform's measured start pose); None connects
        ur_rtde (rig.arm.rtde_driver.RtdeArm) to rig.hardware.arm_host.
    """

    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
    arm: Callable[[np.ndarray], Arm] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s > 0.0):
            raise ValueError(f"connect_timeout_s must be > 0 s, got {self.connect_timeout_s!r}")


def _one_line(text: str) -> str:
    return " ".join(text.split())


def device_error(device: str, address: str, problem: object) -> BadInputError:
    """The one-line error of a device that cannot be used: ``rig.hardware: DEVICE at ADDRESS: PROBLEM``."""
    what = _one_line(str(problem)) or type(problem).__name__
    return BadInputError(f"rig.hardware: {device} at {address}: {what}")


@contextmanager
def _quiet(*loggers: str) -> Iterator[None]:
    """Silence libraries that log connection failures themselves (the run reports them in one line)."""
    saved = [(logging.getLogger(n), logging.getLogger(n).level) for n in loggers]
    for logger, _ in saved:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in saved:
            logger.setLevel(level)


# --- what is measured of the physical world ----------------------------------------------------------------
class MeasuredArm:
    """The arm's latest reading, for the readers of the simulated world's arm (monitor, safety, the log and
    the vehicle's f_b): q, qd, tau (None when the arm does not report joint torques), the tcp wrench (arm_base
    axes, None when not reported) and qdd by backward difference of successive readings."""

    def __init__(self, model: ArmModel, q0: Vec) -> None:
        self.model = model
        self.q = np.asarray(q0, dtype=float).copy()
        self.qd = np.zeros(6)
        self.qdd = np.zeros(6)
        self.tau: Vec | None = None
        self.wrench_tcp: Vec | None = None
        self._t: float | None = None

    def update(self, state: ArmState, t_s: float) -> None:
        """Take a reading at ``t_s``: q, qd, and qdd by the difference of qd since the last reading."""
        qd = np.asarray(state.qd, dtype=float)
        if self._t is not None and t_s > self._t:
            self.qdd = (qd - self.qd) / (t_s - self._t)
        self._t = t_s
        self.q = np.asarray(state.q, dtype=float)
        self.qd = qd
        self.tau = None if state.tau is None else np.asarray(state.tau, dtype=float)
        self.wrench_tcp = None if state.wrench_tcp is None else np.asarray(state.wrench_tcp, dtype=float)

    def base_wrench(self) -> Vec:
        """f_b of paper eq. (14) from the measured joint state (ArmModel.base_wrench, RNEA)."""
        return self.model.base_wrench(self.q, self.qd, self.qdd, self.wrench_tcp)


class MeasuredRig:
    """The physical world as the hardware run measures it, with the reading API of rig.world.World that the
    shared components use: ``arm`` (MeasuredArm), ``tcp_in_world()``, ``arm_mount``, ``camera_rig``, ``obj``
    (None: the object is real), ``t``. The platform pose is its measured feedback (FK of the legs)."""

    def __init__(self, model: ArmModel, q0: Vec, platform: Pose, camera_rig: CameraRig) -> None:
        self.arm = MeasuredArm(model, q0)
        self.platform = platform
        self.arm_mount = DEFAULT_ARM_MOUNT
        self.camera_rig = camera_rig
        self.obj = None
        self.t = 0.0

    def tcp_in_world(self) -> tuple[Pose, Vec]:
        """world -> tcp on the measured platform, and the tcp twist from the arm's own motion (world axes;
        the platform's own velocity is not measured, so it is not in the twist)."""
        base = self.platform @ self.arm_mount
        tcp = base @ self.arm.model.placement(self.arm.q, "tcp")
        twist = self.arm.model.jacobian(self.arm.q, "tcp") @ self.arm.qd
        R = base.rotation
        return tcp, np.concatenate([R @ twist[:3], R @ twist[3:]])


# --- the hardware components -------------------------------------------------------------------------------
class ArmStateComponent(Component):
    """Reads the arm (ros2_control's read) at the arm rate: output ``joints`` (q, qd), ordered before the
    controller; input ``platform`` (the platform's measured top, from the platform component) keeps the
    MeasuredRig's platform pose. ``reset`` (the scheduler calls it just before the first tick) and ``close``
    call ``end_bring_up``: the devices' bring-up loops (the platform's heartbeat) hand over to the run."""

    def __init__(
        self, arm: Arm, measured: MeasuredRig, rate_hz: float, end_bring_up: Callable[[], None] | None = None
    ) -> None:
        super().__init__(
            "arm_state",
            rate_hz=rate_hz,
            inputs={"platform": None},
            outputs={"joints": (measured.arm.q.copy(), measured.arm.qd.copy())},
        )
        self.arm = arm
        self.measured = measured
        self.end_bring_up = end_bring_up

    def reset(self) -> None:
        """End the platform's bring-up heartbeat: the engine's platform ticks take over."""
        if self.end_bring_up is not None:
            self.end_bring_up()

    def close(self) -> None:
        """As :meth:`reset` (the heartbeat must not outlive the run)."""
        self.reset()

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """Read the arm: outputs the joints (q, qd) and the measured state the controller uses."""
        t_s = t_ns / NS_PER_S
        state = self.arm.read()
        self.measured.arm.update(state, t_s)
        self.measured.t = t_s
        if inputs["platform"] is not None:
            self.measured.platform = inputs["platform"]
        return {"joints": (self.measured.arm.q.copy(), self.measured.arm.qd.copy())}


class ArmServoComponent(Component):
    """Writes the arm (ros2_control's write): each new ArmCommand of the controller is streamed as one
    servoJ set point in the same tick; ``stop_arm`` (the safety supervisor's) stops the arm once
    (Arm.stop: UR servoStop, decelerate to rest) and nothing is sent after it."""

    def __init__(self, arm: Arm, rate_hz: float) -> None:
        super().__init__("arm_servo", rate_hz=rate_hz, inputs={"command": None, "stop_arm": False})
        self.arm = arm
        self._command: Any = None
        self._stopped = False

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """A new servo set point of the controller sent to the arm; on the safety's stop, Arm.stop once and
        nothing after it."""
        if self._stopped:
            return {}
        if inputs["stop_arm"]:
            self._stopped = True
            self.arm.stop()
            return {}
        command = inputs["command"]
        if command is not None and command is not self._command:
            self._command = command
            self.arm.servo(command.q, command.qd)
        return {}

    def close(self) -> None:
        """Close the arm (RtdeArm: servoStop and disconnect)."""
        close = getattr(self.arm, "close", None)  # RtdeArm: servoStop and disconnect
        if close is not None:
            close()


class FtDriverComponent(Component):
    """The Net F/T's stream at the arm rate: the newest RDT record taken by the driver (NetFtDriver.poll,
    no blocking). Outputs ``wrench`` (6, ft_sensor axes) and ``stamp`` when a new record arrived; ``bias``:
    the start bias (the controller's ft_bias)."""

    def __init__(self, driver: Any, rate_hz: float, bias: Vec) -> None:
        super().__init__("ft", rate_hz=rate_hz, outputs={"wrench": np.zeros(6), "stamp": None})
        self.driver = driver
        self.bias = np.asarray(bias, dtype=float)
        self._received = driver.stats().received

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """Take the records that arrived: the newest wrench and its stamp, nothing when none is new."""
        self.driver.poll()
        received = self.driver.stats().received
        if received == self._received:  # nothing new: hold the last reading
            return {}
        self._received = received
        return {"wrench": self.driver.read_sample().wrench.copy(), "stamp": t_ns}

    def close(self) -> None:
        """Stop the stream and close the driver."""
        self.driver.close()


class OffloadedCameraComponent(CameraComponent):
    """The camera component with its capture (which blocks until the device delivers a frame) and tag
    detection offloaded to a worker thread: the measurement is delivered just under one frame period after
    the tick (so the next tick finds the worker free). Its capture time is the grab time minus the camera's
    latency (rig.camera.hardware.OpenCVCamera), so the estimator fuses it where it was taken."""

    def __init__(self, camera: Any) -> None:
        super().__init__(camera)
        period_ns = int(NS_PER_S // camera.rate_hz)
        self.latency_ns = max(period_ns - 1_000_000, 1)


# --- connecting the devices --------------------------------------------------------------------------------
class HardwareRig:
    """The devices of one hardware run as they are connected; ``close()`` closes all of them (reverse
    order), as the build does when a later device cannot be reached."""

    def __init__(self, addresses: HardwareAddresses, timeout_s: float) -> None:
        self.addresses = addresses
        self.timeout_s = timeout_s
        self._close: list[Callable[[], None]] = []
        self.heartbeat: BackgroundLoop | None = None

    def close(self) -> None:
        """Close every device opened so far, in reverse order; a failing close does not stop the others."""
        while self._close:
            close = self._close.pop()
            try:
                close()
            except Exception:  # closing a device that already failed: nothing more to do
                pass

    def _opened(self, close: Callable[[], None]) -> None:
        self._close.append(close)

    # platform: the CAN bus, first Status, settle at the start pose, heartbeat
    def connect_platform(self, start: Pose) -> CanStewartPlatform:
        """Open the bus, wait for the controller's first Status (Enable = 0 meanwhile), enable it and drive
        the platform to ``start`` (platform in its base) over PLATFORM_SETTLE_CYCLES, then keep it alive
        with the heartbeat until end_bring_up."""
        a = self.addresses
        where = f"{a.can_interface}:{a.can_channel}"
        try:
            bus = open_bus(a.can_interface, a.can_channel, bitrate=a.can_bitrate)
        except Exception as exc:  # python-can raises interface-specific errors (CanError, OSError, ...)
            raise device_error("platform", where, exc) from None
        driver = CanStewartPlatform(bus, HIL_PLATFORM_GEOMETRY)
        self._opened(driver.close)
        period = 1.0 / driver.rate_hz
        driver.disable()  # Command with Enable = 0: the heartbeat that asks for Status, moving nothing
        deadline = time.monotonic() + self.timeout_s
        for _ in range(math.ceil(self.timeout_s / period) + 1):
            driver.tick()
            if driver.read_status().counter is not None or time.monotonic() >= deadline:
                break
            time.sleep(period)
        driver.poll()
        status = driver.read_status()
        if status.counter is None:
            raise device_error("platform", where, f"no Status frame in {self.timeout_s:g} s")
        driver.enable()
        for _ in range(PLATFORM_SETTLE_CYCLES):  # to the start pose, as the simulated platform is
            driver.set_pose(start)
            driver.tick()
            time.sleep(period)
        driver.poll()
        status = driver.read_status()
        if status.state != PlatformState.ENABLED or status.pose is None:
            state = status.state.name if status.state is not None else "unknown"
            raise device_error("platform", where, f"not enabled after the settle (state {state})")
        # the controller's command watchdog needs the heartbeat until the engine ticks the driver
        self.heartbeat = BackgroundLoop.at_rate("stewart-heartbeat", driver.tick, driver.rate_hz)
        self.heartbeat.start()
        self._opened(self.end_bring_up)
        return driver

    def end_bring_up(self) -> None:
        """The engine takes over the platform's cycle from the bring-up heartbeat (idempotent)."""
        if self.heartbeat is not None:
            self.heartbeat.stop()
            self.heartbeat = None

    # arm: ur_rtde (or the seam), at the start configuration
    def connect_arm(self, q_start: Vec, model: ArmModel, factory: Callable[[Vec], Arm] | None) -> Arm:
        """The arm (ur_rtde at rig.hardware.arm_host, or ``factory``'s stand-in), checked to stand at the
        task's first contact; BadInputError naming the device if it cannot be reached or stands elsewhere."""
        host = self.addresses.arm_host
        if factory is not None:
            arm = factory(q_start)
        else:
            from rig.arm.rtde_driver import RTDE_PORT, RtdeArm

            arm = RtdeArm(host, SERVO, connect_timeout=self.timeout_s)
            try:
                arm.connect()  # BadInputError saying why, after a bounded probe and bounded constructors
            except BadInputError as exc:
                why = str(exc).removeprefix(f"cannot connect to UR at {host}: ")
                raise device_error("arm", f"{host}:{RTDE_PORT}", why) from None
        close = getattr(arm, "close", None)
        if close is not None:
            self._opened(close)
        if not arm.is_connected:
            raise device_error("arm", host, "not connected")
        q = np.asarray(arm.read().q, dtype=float)
        tcp, start = model.placement(q, "tcp"), model.placement(q_start, "tcp")
        dp = float(np.linalg.norm(tcp.position - start.position))
        da = float(np.linalg.norm(rotation_vector(start.rotation.T @ tcp.rotation)))
        dp_max, da_max = START_TOLERANCE
        if dp > dp_max or da > da_max:
            raise device_error(
                "arm",
                host,
                f"the tcp stands {dp * 1e3:.1f} mm / {math.degrees(da):.1f} deg from the task's first "
                f"contact (limit {dp_max * 1e3:g} mm / {math.degrees(da_max):g} deg): "
                f"bring it to q = {np.round(q_start, 4).tolist()} rad first",
            )
        return arm

    # F/T sensor: calibration over TCP, the RDT stream, the start bias
    def connect_ft(self, R_sensor_in_world: np.ndarray) -> tuple[Any, Vec]:
        """The Net F/T driver, streaming, and its bias at the start pose (the mean of FT_BIAS_RECORDS records
        less the tool's weight); BadInputError naming the device if it does not answer."""
        from rig.ft_sensor.driver import NetFtDriver

        a = self.addresses
        where = f"{a.ft_host}:{a.ft_port}"
        try:
            driver = NetFtDriver(
                a.ft_host, a.ft_port, calibration_port=a.ft_calibration_port, timeout_s=self.timeout_s
            )
        except (OSError, ValueError) as exc:
            raise device_error("ft_sensor", f"{a.ft_host}:{a.ft_calibration_port}", exc) from None
        self._opened(driver.close)
        try:
            driver.start()
            records = [driver.wait_for_new().wrench for _ in range(FT_BIAS_RECORDS)]
        except (OSError, TimeoutError) as exc:
            raise device_error("ft_sensor", where, exc) from None
        mean = np.mean(records, axis=0)
        load = FtLoad()
        # the bias: what the sensor reads at rest beyond the tool's weight at the start pose
        bias = mean - (mean - compensate_ft(mean, np.zeros(6), load.mass, load.com, R_sensor_in_world))
        return driver, bias

    # gripper: activate and close on the object, then leave it holding
    def close_gripper(self) -> None:
        """Activate the Robotiq and close it on the object (the run starts grasped), then release the link: it
        keeps holding. BadInputError naming the device if it does not answer."""
        from rig.gripper.driver import GripperError, RobotiqGripper

        a = self.addresses
        port = a.gripper_port
        try:
            with _quiet("pymodbus", "pymodbus.logging"):
                if port.startswith("tcp://"):
                    host, _, number = port.removeprefix("tcp://").rpartition(":")
                    if not host or not number.isdigit():
                        expected = f"expected tcp://HOST:PORT, got {port!r}"
                        raise BadInputError(f"rig.hardware.gripper_port: {expected}")
                    gripper = RobotiqGripper.rtu_over_tcp(
                        host, int(number), a.gripper_slave, timeout_s=GRIPPER_MOTION_TIMEOUT_S
                    )
                else:
                    gripper = RobotiqGripper.serial(port, a.gripper_slave, timeout_s=GRIPPER_MOTION_TIMEOUT_S)
                self._opened(gripper.close)
                gripper.status()  # it answers (the Modbus client's own timeout bounds the wait)
        except (GripperError, RuntimeError, OSError, ValueError) as exc:
            if isinstance(exc, BadInputError):
                raise
            raise device_error("gripper", port, exc) from None
        try:
            with _quiet("pymodbus", "pymodbus.logging"):
                gripper.activate()
                gripper.move(255)  # close on the object (the run starts grasped)
                gripper.wait_until_stopped()
        except GripperError as exc:
            raise device_error("gripper", port, exc) from None
        self._close.remove(gripper.close)
        gripper.close()  # the gripper keeps holding: a Robotiq keeps its last request

    # camera: OpenCV VideoCapture
    def connect_camera(self, rig: CameraRig, rate_hz: float, latency_s: float) -> Any:
        """The OpenCV camera (rig.hardware.camera_serial); BadInputError naming the device if it cannot
        open."""
        import cv2

        from rig.camera.hardware import OpenCVCamera

        name = self.addresses.camera_serial
        source: int | str = int(name) if name.isdigit() else (name or 0)
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # the one error line says it
        try:
            camera = OpenCVCamera(source, rig, rate_hz=rate_hz, latency_s=latency_s)
        except (ValueError, cv2.error) as exc:
            raise device_error("camera", str(source), exc) from None
        finally:
            cv2.utils.logging.setLogLevel(level)
        self._opened(camera.close)
        return camera


def build_hardware_system(
    scenario: Scenario, options: HardwareOptions | None = None
) -> tuple[System, SystemHandles]:
    """The engine System of a scenario on the real rig (module docstring), with the devices connected.

    BadInputError (one line, naming the device and its address) if a device cannot be reached or is not
    ready; every device opened before is closed again. The devices are closed by the components' close()
    at the end of the run (Scheduler.run), or by closing the components of a system that is not run.
    """
    options = options or HardwareOptions()
    addresses = scenario.rig.hardware
    if addresses is None:  # the scenario model requires it with kind = "hardware"
        raise BadInputError("rig.hardware: expected a [rig.hardware] table of device addresses, found none")
    if scenario.faults:
        raise BadInputError("faults: fault injection needs the simulated rig (rig.kind = 'sim')")
    timing = scenario.timing
    model = ArmModel.ur3()
    trajectory = task_trajectory(scenario.task)
    nominal_base = NOMINAL_PLATFORM_POSE @ DEFAULT_ARM_MOUNT
    contact_in_world = nominal_base @ Pose.from_matrix(trajectory.contact_poses[0])
    offset = disturbance_offset(scenario)
    cueing = MotionCueing(HIL_PLATFORM_GEOMETRY, origin=NOMINAL_PLATFORM_POSE)
    p0 = np.asarray(offset(0.0), dtype=float)
    start_cue = cueing.cue(Pose(NOMINAL_PLATFORM_POSE.position + p0, NOMINAL_PLATFORM_POSE.rotation))
    cueing.clips.clear()
    stewart_base_in_world = NOMINAL_PLATFORM_POSE @ HIL_PLATFORM_GEOMETRY.home_pose().inverse()
    camera_rig = task_side_camera_rig()

    devices = HardwareRig(addresses, options.connect_timeout_s)
    try:
        driver = devices.connect_platform(start_cue.pose)
        status = driver.read_status()
        assert status.pose is not None  # connect_platform checked it
        platform_start = stewart_base_in_world @ status.pose
        start_tcp = start_tcp_in_world(scenario.task.kind, contact_in_world)
        q_start = start_configuration(model, trajectory, start_tcp, platform_start)
        arm = devices.connect_arm(q_start, ArmModel.ur3(), options.arm)
        q0 = np.asarray(arm.read().q, dtype=float)
        sensor_in_base = model.placement(q0, "ft_sensor")
        R_sensor_in_world = (platform_start @ DEFAULT_ARM_MOUNT).rotation @ sensor_in_base.rotation
        ft_driver, ft_bias = devices.connect_ft(R_sensor_in_world)
        devices.close_gripper()
        camera = devices.connect_camera(camera_rig, timing.camera_hz, timing.camera_latency_s)

        measured = MeasuredRig(ArmModel.ur3(), q0, platform_start, camera_rig)
        system = System()
        comps: dict[str, Any] = {}
        for component in (
            ArmStateComponent(arm, measured, timing.arm_hz, end_bring_up=devices.end_bring_up),
            FtDriverComponent(ft_driver, timing.arm_hz, ft_bias),
            OffloadedCameraComponent(camera),
            ArmServoComponent(arm, timing.arm_hz),
        ):
            comps[component.name] = system.add(component)
        rig = RigInterfaces(
            world=measured,
            joints="arm_state.joints",
            arm_command="arm_servo.command",
            arm_command_feedback=False,  # read, update, write in one tick (ros2_control)
            arm_stop="arm_servo.stop_arm",
            ft_bias=ft_bias,
            base_wrench=measured.arm.base_wrench,
            camera_covariance=None,
            camera_delay_ns=0,  # the camera's latency is real: its measurements arrive when they are made
            driver=driver,
            stewart=None,
            platform_start=platform_start,
            platform_clock=[0.0],
            platform_now=lambda: measured.platform,
        )
        faults = FaultSchedule(scenario.faults, scenario.seed)
        handles = compose_control_and_task(
            system, comps, scenario, rig, model, trajectory, q0, cueing, offset, faults, True
        )
        system.connect("platform.target", "arm_state.platform", feedback=True)
    except BaseException:
        devices.close()
        raise
    return system, handles
