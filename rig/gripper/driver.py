"""RobotiqGripper: a Robotiq 2F-85 / 2F-140 over Modbus RTU (pymodbus), slave 9, 115200 8N1.

Writes the action request with FC16 at 0x03E8 and reads the status with FC03 at 0x07D0 (registers.py).
Every wait is a loop bounded both in polls and in time; a Modbus error or a missing answer raises
GripperError. The same driver talks RTU over a serial line (:meth:`RobotiqGripper.serial`, the real
gripper) or RTU frames over TCP (:meth:`RobotiqGripper.rtu_over_tcp`: a serial-to-Ethernet gateway in raw
mode, or the simulated gripper).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from pymodbus import FramerType, ModbusException
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.client.base import ModbusBaseSyncClient

from rig.gripper.registers import (
    BAUDRATE,
    COMMAND_ADDRESS,
    DEVICE_ID,
    REGISTER_COUNT,
    STATUS_ADDRESS,
    ActivationStatus,
    GripperCommand,
    GripperStatus,
    ObjectStatus,
)


class GripperError(RuntimeError):
    """The gripper did not answer, answered with a Modbus exception, or did not finish in time."""


class RobotiqGripper:
    """The Robotiq 2F gripper over Modbus: implements :class:`rig.gripper.interface.Gripper`."""

    def __init__(
        self,
        client: ModbusBaseSyncClient,
        device_id: int = DEVICE_ID,
        poll_interval_s: float = 0.02,
        timeout_s: float = 5.0,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1 <= device_id <= 247:
            raise ValueError(f"device_id must be a Modbus slave address 1..247, got {device_id!r}")
        for name, value in (("poll_interval_s", poll_interval_s), ("timeout_s", timeout_s)):
            if not value > 0.0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        self.client = client
        self.device_id = device_id
        self.poll_interval_s = poll_interval_s
        self.timeout_s = timeout_s
        self.sleep = sleep
        self.clock = clock
        if not client.connected and not client.connect():
            raise GripperError(f"cannot connect to the gripper ({client})")

    @classmethod
    def serial(cls, port: str, device_id: int = DEVICE_ID, **kwargs: Any) -> RobotiqGripper:
        """The real gripper on a serial port (e.g. "/dev/ttyUSB0"): RTU, 115200 8N1."""
        client = ModbusSerialClient(
            port, framer=FramerType.RTU, baudrate=BAUDRATE, bytesize=8, parity="N", stopbits=1, timeout=0.5
        )
        return cls(client, device_id, **kwargs)

    @classmethod
    def rtu_over_tcp(
        cls, host: str, port: int, device_id: int = DEVICE_ID, **kwargs: float
    ) -> RobotiqGripper:
        """RTU frames over a TCP connection (raw serial gateway, or the simulated gripper)."""
        client = ModbusTcpClient(host, port=port, framer=FramerType.RTU, timeout=0.5, retries=1)
        return cls(client, device_id, **kwargs)

    def _write(self, command: GripperCommand) -> None:
        try:
            response = self.client.write_registers(
                COMMAND_ADDRESS, command.registers(), device_id=self.device_id
            )
        except ModbusException as exc:
            raise GripperError(f"gripper write failed: {exc}") from exc
        if response.isError():
            raise GripperError(f"gripper write answered {response}")

    def status(self) -> GripperStatus:
        """The gripper's status registers, read over Modbus; GripperError if it does not answer."""
        try:
            response = self.client.read_holding_registers(
                STATUS_ADDRESS, count=REGISTER_COUNT, device_id=self.device_id
            )
        except ModbusException as exc:
            raise GripperError(f"gripper status read failed: {exc}") from exc
        if response.isError() or len(response.registers) != REGISTER_COUNT:
            raise GripperError(f"gripper status read answered {response}")
        return GripperStatus.from_registers(list(response.registers))

    def _wait(
        self, done: Callable[[GripperStatus], bool], what: str, timeout_s: float | None
    ) -> GripperStatus:
        limit = self.timeout_s if timeout_s is None else timeout_s
        deadline = self.clock() + limit
        for _ in range(int(limit / self.poll_interval_s) + 2):
            status = self.status()
            if done(status):
                return status
            if self.clock() >= deadline:
                break
            self.sleep(self.poll_interval_s)
        raise GripperError(f"gripper {what} not done in {limit} s (last status {status})")

    def activate(self, timeout_s: float | None = None) -> GripperStatus:
        """Reset (rACT = 0), then activate (rACT = 1) and wait for gSTA = 3 (activation completed)."""
        self._write(GripperCommand(activate=False, go=False))
        self._write(GripperCommand(activate=True, go=False))
        return self._wait(lambda s: s.activation == ActivationStatus.COMPLETED, "activation", timeout_s)

    def move(self, position: int, speed: int = 255, force: int = 255) -> None:
        """Go to ``position`` (0 open .. 255 closed) with ``speed`` and ``force`` (0..255)."""
        self._write(GripperCommand(activate=True, go=True, position=position, speed=speed, force=force))

    def wait_until_stopped(self, timeout_s: float | None = None) -> GripperStatus:
        """Wait until gOBJ says the fingers stopped: at the request (3) or on an object (1, 2)."""
        return self._wait(lambda s: s.object != ObjectStatus.MOVING, "move", timeout_s)

    def grasp(self, speed: int = 255, force: int = 255, timeout_s: float | None = None) -> bool:
        """Close on whatever is between the fingers; True if an object was detected (gOBJ = 2)."""
        self.move(255, speed, force)
        return self.wait_until_stopped(timeout_s).object_detected

    def close(self) -> None:
        """Close the Modbus connection (the gripper keeps its last request)."""
        self.client.close()
