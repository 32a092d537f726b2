"""The simulated Robotiq 2F: finger motion and object detection behind the real register map.

:class:`SimulatedGripper` is the device (pure, advanced by a clock): activation takes ``activation_time_s``;
the fingers move at the commanded speed (the model's m/s range over 0..255) towards the request and stop
on an object of ``object_width_m`` while closing (gOBJ = 2), else at the request (gOBJ = 3). The current is
taken proportional to the commanded force while gripping (an assumption of the twin; the manual gives none).

:class:`SimulatedGripperServer` serves it with pymodbus as device 9 with RTU framing over TCP on 127.0.0.1
(a serial line needs hardware; the RTU frames - slave id, function, data, CRC - are byte for byte those on
the RS-485 line), so :class:`rig.gripper.driver.RobotiqGripper` drives it unchanged.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable

from pymodbus import FramerType
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import SimData, SimDevice
from pymodbus.simulator.simutils import DataType

from rig.gripper.registers import (
    COMMAND_ADDRESS,
    DEVICE_ID,
    REGISTER_COUNT,
    ROBOTIQ_2F_85,
    STATUS_ADDRESS,
    ActivationStatus,
    Fault,
    GripperCommand,
    GripperModel,
    GripperStatus,
    ObjectStatus,
)

FC_READ_HOLDING = 3
FC_WRITE_MULTIPLE = 16
FULL_SCALE_CURRENT = 60  # gCU (x 10 mA) at full force while gripping: an assumption of the twin


class SimulatedGripper:
    """The gripper's state machine and finger motion, advanced to ``clock()`` on every access."""

    def __init__(
        self,
        model: GripperModel = ROBOTIQ_2F_85,
        activation_time_s: float = 0.5,
        object_width_m: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not activation_time_s >= 0.0:
            raise ValueError(f"activation_time_s must be >= 0, got {activation_time_s!r}")
        self.model = model
        self.activation_time_s = activation_time_s
        self.object_width_m = object_width_m
        self.clock = clock
        self._lock = threading.Lock()
        self._t = clock()
        self.command = GripperCommand(activate=False, go=False)
        self.activation = ActivationStatus.RESET
        self._activation_done_s = 0.0
        self.position = 0.0  # 0 open .. 255 closed (float: motion is continuous)
        self.object = ObjectStatus.MOVING
        self.fault = Fault.NONE
        self._moving = False

    def write(self, registers: list[int]) -> None:
        """The robot wrote the command registers."""
        with self._lock:
            self._advance()
            command = GripperCommand.from_registers(registers)
            if not command.activate:
                self.activation, self._moving, self.fault = ActivationStatus.RESET, False, Fault.NONE
            elif self.activation == ActivationStatus.RESET:
                self.activation = ActivationStatus.IN_PROGRESS
                self._activation_done_s = self._t + self.activation_time_s
            self.command = command
            self._start_motion_if_ready()
            self._advance()

    def read(self) -> list[int]:
        """The status registers now."""
        with self._lock:
            self._advance()
            return self.status().registers()

    def status(self) -> GripperStatus:
        """The twin's status as the real gripper reports it."""
        c = self.command
        gripping = self.object in (ObjectStatus.CONTACT_CLOSING, ObjectStatus.CONTACT_OPENING)
        return GripperStatus(
            activated=self.activation == ActivationStatus.COMPLETED,
            go=c.go,
            activation=self.activation,
            object=self.object,
            fault=int(self.fault),
            position_request=c.position,
            position=int(round(self.position)),
            current=round(FULL_SCALE_CURRENT * c.force / 255) if gripping else (5 if self._moving else 0),
        )

    def _start_motion_if_ready(self) -> None:
        c = self.command
        if not c.go:
            self.fault = Fault.NONE if c.activate else self.fault
            return
        if not c.activate:
            self.fault = Fault.NOT_ACTIVATED
        elif self.activation != ActivationStatus.COMPLETED:
            self.fault = Fault.ACTION_DELAYED  # the move starts when activation completes
        else:
            self.fault, self._moving, self.object = Fault.NONE, True, ObjectStatus.MOVING

    def _advance(self) -> None:
        now = self.clock()
        if self.activation == ActivationStatus.IN_PROGRESS and now >= self._activation_done_s:
            self._move_until(self._activation_done_s)
            self.activation = ActivationStatus.COMPLETED
            self._start_motion_if_ready()
        self._move_until(now)

    def _move_until(self, t: float) -> None:
        dt = max(0.0, t - self._t)
        self._t = max(self._t, t)
        if not self._moving or dt == 0.0:
            return
        c = self.command
        rate = self.model.speed_mps(c.speed) / self.model.stroke_m * 255.0  # position units per s
        target = float(c.position)
        closing = target > self.position
        stop = target
        if closing and self.object_width_m is not None:
            contact = self.model.position_for_opening(self.object_width_m)
            if self.position <= contact < target:
                stop = contact
        step = rate * dt
        if abs(stop - self.position) <= step:
            self.position = stop
            self._moving = False
            self.object = ObjectStatus.CONTACT_CLOSING if stop != target else ObjectStatus.AT_REQUEST
        else:
            self.position += step if stop > self.position else -step


class SimulatedGripperServer:
    """Serves a SimulatedGripper as Modbus device 9, RTU framing over TCP on 127.0.0.1 (port 0: ephemeral)."""

    def __init__(
        self, gripper: SimulatedGripper | None = None, host: str = "127.0.0.1", port: int = 0
    ) -> None:
        self.gripper = gripper or SimulatedGripper()
        self.requests = 0
        device = SimDevice(
            id=DEVICE_ID,
            simdata=[
                SimData(address=COMMAND_ADDRESS, count=REGISTER_COUNT, values=0, datatype=DataType.REGISTERS),
                SimData(address=STATUS_ADDRESS, count=REGISTER_COUNT, values=0, datatype=DataType.REGISTERS),
            ],
            action=self._action,
        )
        self._loop = asyncio.new_event_loop()
        self._server: ModbusTcpServer | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, args=(device, host, port), name="gripper-sim", daemon=True
        )
        self._thread.start()
        if not self._started.wait(5.0) or self._server is None:
            raise RuntimeError(f"simulated gripper server did not start: {self._error}")
        self.host = host
        self.port = self._server.transport.sockets[0].getsockname()[1]  # type: ignore[union-attr]

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> None:
        """Called by pymodbus on every access: the robot's write goes to the gripper; a status read is
        answered with the gripper's state at that instant."""
        self.requests += 1
        if function_code == FC_WRITE_MULTIPLE and address == COMMAND_ADDRESS and set_values is not None:
            if len(set_values) == REGISTER_COUNT:
                self.gripper.write([int(v) for v in set_values])
        offset = STATUS_ADDRESS - start_address
        if 0 <= offset and offset + REGISTER_COUNT <= len(registers):
            registers[offset : offset + REGISTER_COUNT] = self.gripper.read()
        return None

    def _run(self, device: SimDevice, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)

        async def listen() -> None:
            server = ModbusTcpServer(device, framer=FramerType.RTU, address=(host, port))
            await server.serve_forever(background=True)
            self._server = server

        try:
            self._loop.run_until_complete(listen())
        except BaseException as exc:  # reported by __init__
            self._error = exc
            self._started.set()
            return
        self._started.set()
        self._loop.run_forever()

    def close(self) -> None:
        """Stop the server and its thread."""
        if self._server is not None and self._loop.is_running():
            asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop).result(2.0)
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=2.0)
        if not self._loop.is_running():
            self._loop.close()
