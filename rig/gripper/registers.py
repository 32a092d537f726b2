"""The Robotiq 2F-85 / 2F-140 Modbus register map (Robotiq 2F instruction manual, "Control" section).

Robot output (written with FC16 at 0x03E8, 3 registers = 6 bytes, register = byte 2k << 8 | byte 2k+1):
  byte 0 action request: rACT bit 0 (activate), rGTO bit 3 (go to position), rATR bit 4 (auto release)
  byte 3 rPR position request 0 (open) .. 255 (closed); byte 4 rSP speed 0..255; byte 5 rFR force 0..255
Robot input (read with FC03 at 0x07D0, 3 registers):
  byte 0 gripper status: gACT bit 0, gGTO bit 3, gSTA bits 4-5, gOBJ bits 6-7
  byte 2 gFLT fault; byte 3 gPR position request echo; byte 4 gPO position; byte 5 gCU current (x 10 mA)
Both sides (RobotiqGripper and the simulated gripper) encode and decode through this module only.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

DEVICE_ID = 9
BAUDRATE = 115200
COMMAND_ADDRESS = 0x03E8
STATUS_ADDRESS = 0x07D0
REGISTER_COUNT = 3


class ActivationStatus(enum.IntEnum):
    """gSTA."""

    RESET = 0
    IN_PROGRESS = 1
    COMPLETED = 3


class ObjectStatus(enum.IntEnum):
    """gOBJ: why the fingers are where they are."""

    MOVING = 0  # moving towards the requested position, no object
    CONTACT_OPENING = 1  # stopped by an object while opening (inner grip)
    CONTACT_CLOSING = 2  # stopped by an object while closing (outer grip)
    AT_REQUEST = 3  # at the requested position: no object (or it was lost)


class Fault(enum.IntEnum):
    """gFLT codes the simulated gripper raises (the real gripper has more: see the manual)."""

    NONE = 0x00
    ACTION_DELAYED = 0x05  # activation must complete before the action
    NOT_ACTIVATED = 0x07  # the activation bit must be set before the action


def _byte(name: str, value: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 255:
        raise ValueError(f"{name} must be an integer 0..255, got {value!r}")
    return value


@dataclass(frozen=True)
class GripperCommand:
    """The robot output registers."""

    activate: bool
    go: bool
    position: int = 0
    speed: int = 255
    force: int = 255
    auto_release: bool = False

    def __post_init__(self) -> None:
        for name in ("position", "speed", "force"):
            _byte(name, getattr(self, name))

    def registers(self) -> list[int]:
        """The command's three output registers (action request, position, speed and force)."""
        action = int(self.activate) | int(self.go) << 3 | int(self.auto_release) << 4
        return [action << 8, self.position, self.speed << 8 | self.force]

    @staticmethod
    def from_registers(registers: list[int]) -> GripperCommand:
        """The command in three output registers; ValueError for a wrong count or a value beyond 16 bits."""
        if len(registers) != REGISTER_COUNT or any(not 0 <= r <= 0xFFFF for r in registers):
            raise ValueError(f"registers must be {REGISTER_COUNT} 16-bit values, got {registers!r}")
        action = registers[0] >> 8
        return GripperCommand(
            activate=bool(action & 0x01),
            go=bool(action & 0x08),
            position=registers[1] & 0xFF,
            speed=registers[2] >> 8,
            force=registers[2] & 0xFF,
            auto_release=bool(action & 0x10),
        )


@dataclass(frozen=True)
class GripperStatus:
    """The robot input registers, decoded."""

    activated: bool  # gACT
    go: bool  # gGTO
    activation: ActivationStatus | int  # gSTA
    object: ObjectStatus  # gOBJ
    fault: int  # gFLT
    position_request: int  # gPR echo
    position: int  # gPO, 0 open .. 255 closed
    current: int  # gCU, x 10 mA

    @property
    def ready(self) -> bool:
        """Activated and without a fault: the gripper takes motion requests."""
        return self.activation == ActivationStatus.COMPLETED and self.fault == Fault.NONE

    @property
    def object_detected(self) -> bool:
        """Grasp detection: the fingers stopped on an object (gOBJ 1 or 2)."""
        return self.object in (ObjectStatus.CONTACT_OPENING, ObjectStatus.CONTACT_CLOSING)

    def registers(self) -> list[int]:
        """The status's three input registers (gripper status, fault, position echo, position, current)."""
        status = int(self.activated) | int(self.go) << 3 | (int(self.activation) & 0x3) << 4
        status |= int(self.object) << 6
        return [
            status << 8,
            _byte("fault", self.fault) << 8 | _byte("position_request", self.position_request),
            _byte("position", self.position) << 8 | _byte("current", self.current),
        ]

    @staticmethod
    def from_registers(registers: list[int]) -> GripperStatus:
        """The status in three input registers; ValueError for a wrong count or a value beyond 16 bits."""
        if len(registers) != REGISTER_COUNT or any(not 0 <= r <= 0xFFFF for r in registers):
            raise ValueError(f"registers must be {REGISTER_COUNT} 16-bit values, got {registers!r}")
        status = registers[0] >> 8
        sta = (status >> 4) & 0x3
        return GripperStatus(
            activated=bool(status & 0x01),
            go=bool(status & 0x08),
            activation=ActivationStatus(sta) if sta in ActivationStatus._value2member_map_ else sta,
            object=ObjectStatus((status >> 6) & 0x3),
            fault=registers[1] >> 8,
            position_request=registers[1] & 0xFF,
            position=registers[2] >> 8,
            current=registers[2] & 0xFF,
        )


@dataclass(frozen=True)
class GripperModel:
    """Stroke and the speed and force ranges that 0..255 map onto (Robotiq 2F datasheets)."""

    name: str
    stroke_m: float
    speed_min_mps: float
    speed_max_mps: float
    force_min_n: float
    force_max_n: float

    def opening_m(self, position: float) -> float:
        """Finger opening (m) at a position 0 (open) .. 255 (closed), taken linear."""
        return self.stroke_m * (1.0 - position / 255.0)

    def position_for_opening(self, opening_m: float) -> float:
        """The position request (0 open .. 255 closed) of a finger opening in m."""
        return 255.0 * (1.0 - opening_m / self.stroke_m)

    def speed_mps(self, speed: int) -> float:
        """The finger speed in m/s of a speed request 0..255 (linear between the model's limits)."""
        return self.speed_min_mps + (self.speed_max_mps - self.speed_min_mps) * speed / 255.0

    def force_n(self, force: int) -> float:
        """The grip force in N of a force request 0..255 (linear between the model's limits)."""
        return self.force_min_n + (self.force_max_n - self.force_min_n) * force / 255.0


ROBOTIQ_2F_85 = GripperModel("2F-85", 0.085, 0.020, 0.150, 20.0, 235.0)
ROBOTIQ_2F_140 = GripperModel("2F-140", 0.140, 0.030, 0.250, 10.0, 125.0)
