"""The gripper's hardware interface: one Protocol, the Robotiq Modbus driver and a simulated gripper.

:class:`rig.gripper.driver.RobotiqGripper` implements :class:`Gripper`; the simulated twin
(:class:`rig.gripper.simulated.SimulatedGripperServer`) is a Modbus server with the Robotiq register map, so
the same driver runs the simulated and the real gripper.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from rig.gripper.registers import GripperStatus


@runtime_checkable
class Gripper(Protocol):
    """A parallel gripper commanded in Robotiq's 0..255 units (position 0 open, 255 closed)."""

    def activate(self) -> GripperStatus:
        """Reset and activate; returns the status once activation completed."""
        ...

    def move(self, position: int, speed: int = 255, force: int = 255) -> None:
        """Start a move to ``position`` with ``speed`` and ``force`` (each 0..255)."""
        ...

    def status(self) -> GripperStatus:
        """The gripper's current status."""
        ...

    def wait_until_stopped(self) -> GripperStatus:
        """Block until the fingers stopped (at the request or on an object)."""
        ...

    def close(self) -> None:
        """Release the connection."""
        ...
