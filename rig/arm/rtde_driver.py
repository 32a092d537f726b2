"""A real UR arm over RTDE, with ur_rtde 1.6.5 (SDU Robotics), behind the `Arm` interface.

RTDEControlInterface / RTDEReceiveInterface with frequency -1 pick the controller's rate (125 Hz on a
CB3, 500 Hz on an e-Series). `servo` streams servoJ(q, speed, acc, time, lookahead, gain); ur_rtde ignores
speed and acc in servoJ, so the commanded joint velocity only goes through the driver's speed-limit check.
`read` returns getActualQ/QD, getActualCurrent, getActualTCPForce (the controller's tcp force estimate,
passed through in the controller's own sign convention and base axes: its sign has not been checked against
a robot), and, if ``read_joint_torques``, getJointTorques. That one is off by default: it is a call on the
control interface rather than a field of the receive stream (its cost per call is not measured here), and
not every controller firmware offers it.

Connecting never hangs: the RTDE port is probed with a bounded TCP connect first, and the ur_rtde
constructors (which block in C++) run in a worker thread that is given ``connect_timeout`` seconds.
Without a robot, only the construction and error paths can be exercised (tests/rig/arm/test_rtde_driver.py).
"""

from __future__ import annotations

import socket
import threading
from typing import Any

import numpy as np

from hil.errors import BadInputError
from rig.arm.interface import ArmState, ServoJParams, Vec, check_joint_vector

RTDE_PORT = 30004  # the RTDE interface port of every UR controller (fixed by UR)


def _probe_tcp(host: str, port: int, timeout: float) -> None:
    """Raise OSError unless a TCP connection to host:port opens within timeout seconds."""
    with socket.create_connection((host, port), timeout=timeout):
        pass


def _call_with_timeout(fn: Any, timeout: float) -> Any:
    """fn() in a daemon thread; TimeoutError if it has not returned after timeout seconds."""
    result: dict[str, Any] = {}

    def target() -> None:
        try:
            result["value"] = fn()
        except BaseException as exc:  # re-raised in the caller's thread
            result["error"] = exc

    worker = threading.Thread(target=target, daemon=True, name="ur_rtde-connect")
    worker.start()
    worker.join(timeout)
    if worker.is_alive():
        raise TimeoutError(f"no answer within {timeout:g} s")
    if "error" in result:
        raise result["error"]
    return result["value"]


class RtdeArm:
    """A UR arm (CB3 or e-Series) driven with servoJ over RTDE; implements `rig.arm.interface.Arm`.

    Parameters
    ----------
    host: the controller's IP address or host name.
    servo: servoJ's time, lookahead and gain.
    frequency: RTDE frequency in Hz; -1 lets the controller choose (125 Hz on CB3).
    qd_max: joint speed limits (rad/s); a command above them is refused before it is sent.
    connect_timeout: seconds allowed for connecting (probe and ur_rtde constructors each).
    read_joint_torques: also read getJointTorques in `read` (module docstring).
    """

    def __init__(
        self,
        host: str,
        servo: ServoJParams | None = None,
        frequency: float = -1.0,
        qd_max: Vec | None = None,
        connect_timeout: float = 3.0,
        read_joint_torques: bool = False,
    ) -> None:
        if not isinstance(host, str) or not host.strip():
            raise ValueError(f"host must be a non-empty address string, got {host!r}")
        if not (frequency == -1.0 or (np.isfinite(frequency) and 0.0 < frequency <= 500.0)):
            raise ValueError(f"frequency must be -1 (controller's rate) or in (0, 500] Hz, got {frequency}")
        if not (np.isfinite(connect_timeout) and connect_timeout > 0.0):
            raise ValueError(f"connect_timeout must be > 0 s, got {connect_timeout}")
        self.host = host.strip()
        self.servo_params = servo if servo is not None else ServoJParams()
        self.frequency = float(frequency)
        # UR3 CB3: 180 deg/s base, shoulder, elbow; 360 deg/s wrists (UR3 CB3 technical specifications).
        default_qd_max = np.deg2rad([180.0, 180.0, 180.0, 360.0, 360.0, 360.0])
        self.qd_max = default_qd_max if qd_max is None else check_joint_vector(qd_max, "qd_max")
        self.connect_timeout = float(connect_timeout)
        self.read_joint_torques = bool(read_joint_torques)
        self._control: Any = None
        self._receive: Any = None

    def connect(self) -> None:
        """Open the RTDE control and receive interfaces; BadInputError if the robot cannot be reached."""
        where = f"cannot connect to UR at {self.host}"
        try:
            import rtde_control
            import rtde_receive
        except ImportError as exc:
            raise BadInputError(f"{where}: ur_rtde is not installed ({exc})") from None
        try:
            _probe_tcp(self.host, RTDE_PORT, self.connect_timeout)
            self._receive = _call_with_timeout(
                lambda: rtde_receive.RTDEReceiveInterface(self.host, self.frequency), self.connect_timeout
            )
            self._control = _call_with_timeout(
                lambda: rtde_control.RTDEControlInterface(self.host, self.frequency), self.connect_timeout
            )
        except (OSError, RuntimeError, TimeoutError) as exc:
            self.close()
            raise BadInputError(f"{where}: {exc}") from None

    @property
    def is_connected(self) -> bool:
        """True while both RTDE interfaces (control and receive) report a connection."""
        return (
            self._control is not None
            and self._receive is not None
            and bool(self._control.isConnected())
            and bool(self._receive.isConnected())
        )

    def _require_connection(self) -> None:
        if not self.is_connected:
            raise BadInputError(f"UR at {self.host} is not connected (call connect())")

    def servo(self, q_cmd: Vec, qd_cmd: Vec) -> None:
        """Send one servoJ set point. ValueError (nothing sent) on a non-finite or over-speed command."""
        q = check_joint_vector(q_cmd, "q_cmd")
        qd = check_joint_vector(qd_cmd, "qd_cmd")
        if np.any(np.abs(qd) > self.qd_max * (1.0 + 1e-9)):  # a command clamped at the limit passes
            raise ValueError(f"qd_cmd exceeds the joint speed limits {self.qd_max}: {qd}")
        self._require_connection()
        p = self.servo_params
        # speed and acceleration are unused by ur_rtde's servoJ (its docstring): pass 0.
        self._control.servoJ(q.tolist(), 0.0, 0.0, p.time, p.lookahead, p.gain)

    def read(self) -> ArmState:
        """The controller's latest joint state (timestamp: the controller's time since power-on, s)."""
        self._require_connection()
        r = self._receive
        tau = None
        if self.read_joint_torques:
            try:
                tau = np.asarray(self._control.getJointTorques(), dtype=float)
            except RuntimeError:  # not offered by this controller/firmware
                tau = None
            if tau is not None and tau.shape != (6,):
                tau = None
        return ArmState(
            t=float(r.getTimestamp()),
            q=np.asarray(r.getActualQ(), dtype=float),
            qd=np.asarray(r.getActualQd(), dtype=float),
            tau=tau,
            current=np.asarray(r.getActualCurrent(), dtype=float),
            wrench_tcp=np.asarray(r.getActualTCPForce(), dtype=float),
        )

    def stop(self) -> None:
        """servoStop: leave servo mode, decelerate the joints (no-op when not connected)."""
        if self._control is not None and self._control.isConnected():
            self._control.servoStop()

    def close(self) -> None:
        """Stop servoing and disconnect both interfaces."""
        try:
            self.stop()
        finally:
            for iface in (self._control, self._receive):
                if iface is not None:
                    iface.disconnect()
            self._control = None
            self._receive = None

    def __enter__(self) -> RtdeArm:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
