"""`hil run` on rig.kind = "hardware": the hardware composition driving the project's device twins through
the real drivers and protocols, and the one-line error of an unreachable device.

The devices here: the platform's simulated CAN controller (rig.stewart.simulated, threaded, real time) on a
python-can ``virtual`` channel; the ATI Net F/T twin (rig.ft_sensor.simulated: RDT over UDP and the
calibration over TCP on 127.0.0.1, threaded); the Robotiq twin (rig.gripper.simulated: pymodbus, RTU frames
over TCP on 127.0.0.1, addressed as gripper_port = "tcp://HOST:PORT", the raw serial-gateway form; a serial
line would need pyserial, which is not installed here); the camera is OpenCV's VideoCapture on a lossless
video of frames rendered for the rig's camera (rig.camera.render) with the platform at its nominal pose.
The arm is the one device stood in: ur_rtde needs a real UR controller (RTDE + URScript) and there is no
RTDE server twin, so HardwareOptions.arm gives the arm interface's simulated implementation
(WallClockSimulatedArm: rig.arm.sim.SimulatedArm free-running on the wall clock); ur_rtde is not faked.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can.interfaces.virtual as virtual_can
import cv2
import numpy as np
import pytest

from hil.cli import main
from hil.errors import BadInputError
from hil.log import iter_messages, log_info
from hil.scenario import load_scenario
from hil.system.build import HIL_PLATFORM_GEOMETRY, SERVO, build_system, task_side_camera_rig
from hil.system.cli_support import summary
from hil.system.hardware import HardwareOptions
from hil.system.run import HARDWARE_PACING_NOTE, run_scenario
from rig.arm.interface import ArmState, Vec
from rig.arm.sim import SimulatedArm
from rig.camera.render import TagRenderer
from rig.ft_sensor.simulated import DEFAULT_BIAS
from rig.gripper.simulated import SimulatedGripper, SimulatedGripperServer
from rig.stewart.driver import open_bus
from rig.stewart.simulated import SimulatedStewartController
from rig.world import NOMINAL_PLATFORM_POSE

TIMEOUT_S = 0.3


def _closed_port() -> int:
    """A local TCP/UDP port nobody listens on (bound once, then released)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _video(path: Path, frames: int) -> str:
    """A lossless video of the rig camera's view with the platform at its nominal pose (still)."""
    rig = task_side_camera_rig()
    k = rig.intrinsics
    image = TagRenderer(k, rig.tag).render(rig.tag_in_camera(NOMINAL_PLATFORM_POSE))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30, (k.width, k.height), False)
    assert writer.isOpened()
    for _ in range(frames):
        writer.write(image)
    writer.release()
    return str(path)


# The Net F/T twin in a process of its own, as the sensor is a device of its own: streaming at 500 Hz from
# a thread of this process it would share the GIL with the engine loop and the camera worker.
FT_TWIN = """
import sys
from rig.ft_sensor.simulated import SimulatedNetFt
sensor = SimulatedNetFt()  # zero load: its bias (DEFAULT_BIAS) and noise, 500 Hz, 127.0.0.1
sensor.start()
print(sensor.port, sensor.calibration_port, flush=True)
sys.stdin.read()  # until the test closes our stdin
sensor.close()
"""
REPO = Path(__file__).resolve().parents[3]


class FtTwinProcess:
    """SimulatedNetFt served by a child process on 127.0.0.1 (ephemeral ports)."""

    def __init__(self) -> None:
        pipes = {"stdin": subprocess.PIPE, "stdout": subprocess.PIPE}
        self.proc = subprocess.Popen([sys.executable, "-c", FT_TWIN], cwd=REPO, text=True, **pipes)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # bounded by the child: it prints at once or exits
        self.port, self.calibration_port = (int(v) for v in line.split())

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()  # our own child, by its handle
            self.proc.wait(timeout=5.0)


class Twins:
    """The device twins of one test, on 127.0.0.1 / a private virtual CAN channel."""

    def __init__(self, tmp_path: Path, frames: int = 80) -> None:
        self.channel = f"hw-test-{uuid.uuid4().hex}"
        self.platform = SimulatedStewartController(open_bus("virtual", self.channel), HIL_PLATFORM_GEOMETRY)
        self.platform.start()
        self.ft = FtTwinProcess()
        self.gripper = SimulatedGripperServer(SimulatedGripper(activation_time_s=0.1))
        self.video = _video(tmp_path / "camera.mkv", frames)

    def addresses(self, **override: object) -> dict[str, object]:
        a: dict[str, object] = {
            "arm_host": "127.0.0.1",
            "ft_host": "127.0.0.1",
            "ft_port": self.ft.port,
            "ft_calibration_port": self.ft.calibration_port,
            "can_interface": "virtual",
            "can_channel": self.channel,
            "gripper_port": f"tcp://127.0.0.1:{self.gripper.port}",
            "camera_serial": self.video,
        }
        return a | override

    def close(self) -> None:
        self.gripper.close()
        self.ft.close()
        self.platform.close()


def _toml_value(v: object) -> str:
    return f'"{v}"' if isinstance(v, str) else str(v)


def _scenario_file(tmp_path: Path, addresses: dict[str, object], duration_s: float = 1.0) -> Path:
    lines = [
        'name = "hw-hold"',
        f"duration_s = {duration_s}",
        "[rig]",
        'kind = "hardware"',
        "[rig.hardware]",
        *(f"{k} = {_toml_value(v)}" for k, v in addresses.items()),
        "[task]",
        'kind = "hold"',
        "[disturbance]",
        'kind = "none"',
        "[optimise]",
        "dims = 0",
        # the twins and this loop share a loaded 2-core machine: a device stream may fall silent for
        # longer than the default 3 periods (made for a dedicated rig) before the safe stop
        "[safety.limits]",
        "watchdog_periods = 10",
    ]
    path = tmp_path / "hw.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


class WallClockSimulatedArm(SimulatedArm):
    """rig.arm.sim.SimulatedArm free-running on the wall clock, as a real arm's controller runs: every
    read() and servo() first advances its physics to now in sub-steps of at most ``max_step`` (no contact
    wrench: nothing touches it), catching up at most ``max_catch_up_s`` at once. The stand-in for the UR in a
    hardware run without one (HardwareOptions.arm), since ur_rtde only talks to a UR controller or URSim."""

    def __init__(
        self,
        *args: Any,
        clock: Callable[[], float] = time.monotonic,
        max_step: float = 1e-3,
        max_catch_up_s: float = 0.1,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.clock = clock
        self.max_step = max_step
        self.max_catch_up_s = max_catch_up_s
        self._last: float | None = None

    def _advance(self) -> None:
        now = self.clock()
        if self._last is not None:
            span = min(now - self._last, self.max_catch_up_s)
            n = math.ceil(span / self.max_step - 1e-9) if span > 0.0 else 0  # 25.0000000004 is 25 steps
            for _ in range(n):
                self.step(span / n)
        self._last = now

    def read(self) -> ArmState:
        self._advance()
        return super().read()

    def servo(self, q_cmd: Vec, qd_cmd: Vec) -> None:
        self._advance()
        super().servo(q_cmd, qd_cmd)


def _stand_in_arm(q_start):
    return WallClockSimulatedArm(q0=q_start, servo=SERVO)


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_a_hardware_run_on_the_device_twins_runs_to_the_end_and_logs(tmp_path):
    twins = Twins(tmp_path, frames=40)
    log = tmp_path / "hw.mcap"
    try:
        scenario = load_scenario(str(_scenario_file(tmp_path, twins.addresses())))
        options = HardwareOptions(connect_timeout_s=1.0, arm=_stand_in_arm)
        result = run_scenario(scenario, log_path=log, hardware=options)
        requests = twins.gripper.requests
        gripper = twins.gripper.gripper.status()
    finally:
        twins.close()
    m = result.metrics
    assert result.sim_time_s == pytest.approx(1.0) and not m["interrupted"]
    assert m["safety_stop"] is None, m["safety_events"]
    assert result.engine["realtime"] is True  # forced: the scenario did not ask for real time
    assert result.wall_time_s >= 1.0  # paced by the wall clock
    assert m["events"][0]["text"] == HARDWARE_PACING_NOTE
    assert summary(result).splitlines()[1] == "  rig: hardware, paced by the wall clock (real time forced)"
    # the gripper was activated and closed over Modbus before the run (2F-85 closed: position 255 request)
    assert requests >= 3 and gripper.ready and gripper.position > 200

    info = log_info(log)
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    # exact tick counts over [0, 1 s): 125 Hz -> 125; 33 Hz -> round(k 1e9 / 33) < 1e9, k = 0..32 -> 33
    for topic in ("/arm/joints", "/arm/command", "/tcp/pose", "/tf", "/base_motion", "/contact/wrench"):
        assert counts[topic] == 125, topic
    # the F/T twin streams at 500 Hz from its own thread: a tick logs a reading when a new record arrived
    # since the last (on a loaded machine not every tick), and the readings are the twin's: its unloaded
    # offset (DEFAULT_BIAS) plus noise of sigma 0.02 N, through RDT counts and the calibration
    forces = np.array([[m.data["force"][k] for k in "xyz"] for m in iter_messages(log, "/ft/wrench")])
    assert 0 < len(forces) <= 125
    np.testing.assert_allclose(forces.mean(axis=0), DEFAULT_BIAS[:3], atol=0.02)
    # the start bias (the mean reading at rest minus the tool's weight at the start pose) leaves the
    # compensated contact wrench at the noise: f_m = raw - bias - weight(pose) ~ 0 while the arm holds still
    contact = np.array([[m.data["force"][k] for k in "xyz"] for m in iter_messages(log, "/contact/wrench")])
    assert np.abs(contact).max() < 0.3
    assert counts["/platform/pose"] == counts["/vehicle/pose"] == 33
    # 30 Hz camera frames k = 0..29, each delivered 32.33 ms after its tick (offloaded); the estimator
    # (125 Hz) fuses each at its next tick, except the last (delivered at 0.999 s, after its tick at 0.992 s)
    assert counts["/tag/pose"] == 29
    ticks: dict[str, int] = {}
    for msg in iter_messages(log, "/engine/timing"):
        ticks[msg.data["component"]] = ticks.get(msg.data["component"], 0) + msg.data["count"]
    assert ticks["arm_state"] == ticks["arm_servo"] == ticks["ft"] == ticks["arm"] == 125
    assert ticks["camera"] == 30 and "world" not in ticks  # no simulated world on the hardware rig
    (first,) = [e for e in iter_messages(log, "/events")][:1]
    assert first.data["message"] == HARDWARE_PACING_NOTE and first.log_time_ns == 0
    assert {"scenario", "result", "timing"} <= set(info["metadata"])
    assert not [t for t in threading.enumerate() if t.name == "stewart-heartbeat"]


@pytest.mark.parametrize(
    "device", ["ft_sensor", "gripper", "gripper_serial", "camera", "arm", "arm_elsewhere"]
)
def test_an_unreachable_device_ends_the_build_with_one_line_and_closes_what_was_opened(tmp_path, device):
    twins = Twins(tmp_path, frames=1)
    port = _closed_port()
    where = {
        "ft_sensor": ({"ft_calibration_port": port}, f"ft_sensor at 127.0.0.1:{port}"),
        "gripper": ({"gripper_port": f"tcp://127.0.0.1:{port}"}, f"gripper at tcp://127.0.0.1:{port}"),
        # a serial line: no such port (or, as here, pyserial not installed: pymodbus says so)
        "gripper_serial": ({"gripper_port": str(tmp_path / "ttyX")}, f"gripper at {tmp_path / 'ttyX'}: "),
        "camera": ({"camera_serial": str(tmp_path / "missing.mkv")}, "camera at "),
        "arm": ({}, "arm at 127.0.0.1:30004"),  # ur_rtde itself: no UR controller's RTDE port there
        # reachable, but not at the task's first contact: the wrist turned by 0.2 rad (11.5 deg > 5 deg)
        "arm_elsewhere": ({}, "arm at 127.0.0.1: the tcp stands "),
    }
    override, expected = where[device]
    fds = _open_fds()
    try:
        scenario = load_scenario(str(_scenario_file(tmp_path, twins.addresses(**override))))
        arms = {"arm": None, "arm_elsewhere": lambda q: _stand_in_arm(q + np.array([0, 0, 0, 0, 0, 0.2]))}
        options = HardwareOptions(connect_timeout_s=TIMEOUT_S, arm=arms.get(device, _stand_in_arm))
        with pytest.raises(BadInputError) as info:
            run_scenario(scenario, log_path=tmp_path / "never.mcap", hardware=options)
        # the platform, connected first, was closed again: the twin's bus is the channel's only one left
        assert len(virtual_can.channels[twins.channel]) == 1
    finally:
        twins.close()
    text = str(info.value)
    print(text)
    assert text.startswith(f"rig.hardware: {expected}") and "\n" not in text
    assert not (tmp_path / "never.mcap").exists()  # nothing ran
    assert not [t for t in threading.enumerate() if t.name == "stewart-heartbeat"]
    assert _open_fds() <= fds + 1  # the video file writer's handle aside, every socket and bus was closed


def test_an_unreachable_platform_is_one_cli_error_line_with_exit_2(tmp_path, capsys):
    # No platform controller on the virtual channel: no Status frame within the default timeout (2 s).
    channel = f"hw-test-absent-{uuid.uuid4().hex}"
    path = _scenario_file(
        tmp_path, {"arm_host": "127.0.0.1", "can_interface": "virtual", "can_channel": channel}
    )
    code = main(["run", str(path), "--log", str(tmp_path / "never.mcap"), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.splitlines() == [
        f"hil: error: rig.hardware: platform at virtual:{channel}: no Status frame in 2 s"
    ]
    assert channel not in virtual_can.channels  # the driver's bus was shut down
    assert not (tmp_path / "never.mcap").exists()


def test_the_hardware_system_reads_updates_and_writes_in_one_tick_and_closes_when_not_run(tmp_path):
    twins = Twins(tmp_path, frames=1)
    try:
        scenario = load_scenario(str(_scenario_file(tmp_path, twins.addresses())))
        options = HardwareOptions(connect_timeout_s=1.0, arm=_stand_in_arm)
        system, handles = build_system(scenario, hardware=options)
        order = [c.name for c in system.order()]
        # ros2_control's cycle: read the arm, update the controller, write the set point, at the same tick
        assert order.index("arm_state") < order.index("arm") < order.index("arm_servo")
        assert "world" not in order and {"ft", "camera", "platform", "safety", "monitor"} <= set(order)
        assert handles.world.obj is None and handles.platform_now() is handles.world.platform
        heartbeats = [t for t in threading.enumerate() if t.name == "stewart-heartbeat"]
        assert len(heartbeats) == 1  # the platform is kept alive until the run starts
        for component in system.components.values():  # a built system that is not run is closed so
            component.close()
        heartbeats[0].join(timeout=2.0)
        assert not heartbeats[0].is_alive()
        assert len(virtual_can.channels[twins.channel]) == 1  # only the twin's bus is left on the channel
    finally:
        twins.close()


def test_the_wall_clock_arm_steps_the_simulated_arm_by_the_time_that_passed():
    # A clock we move by hand: 25 ms pass between two reads; the stand-in must then be exactly a
    # SimulatedArm stepped 25 times by 1 ms with the same set point (the same physics, nothing else).
    now = [10.0]
    arm = WallClockSimulatedArm(servo=SERVO, clock=lambda: now[0])
    reference = SimulatedArm(servo=SERVO)
    q_cmd = reference.q + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.02])
    arm.servo(q_cmd, np.zeros(6))  # first call: starts the clock, no physics yet
    reference.servo(q_cmd, np.zeros(6))
    now[0] += 0.025
    state = arm.read()
    for _ in range(25):
        reference.step(1e-3)
    np.testing.assert_allclose(state.q, reference.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.qd, reference.qd, rtol=0, atol=1e-12)
    assert abs(state.q[5] - q_cmd[5]) < 0.02  # it moved towards the set point
    now[0] += 5.0  # a long stall is caught up by at most max_catch_up_s (0.1 s: 100 steps)
    arm.read()
    assert arm.t == pytest.approx(0.125, abs=1e-9)
