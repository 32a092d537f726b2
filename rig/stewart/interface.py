"""The Stewart platform's hardware interface: one Protocol, a CAN driver and a simulated controller behind it.

The host side (:class:`rig.stewart.driver.CanStewartPlatform`) implements :class:`StewartPlatform`; the
simulated twin (:class:`rig.stewart.simulated.SimulatedStewartController`) is the platform's controller on
the other end of the same CAN bus, so the driver is the same on the simulated and the real rig.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig import vec3


class PlatformState(enum.IntEnum):
    """The controller's state, as in the DBC's Status.State value table."""

    DISABLED = 0
    ENABLED = 1
    STOPPED = 2
    FAULT = 3


class PlatformFault(enum.IntEnum):
    """Status.Fault codes."""

    NONE = 0
    SETPOINT_TIMEOUT = 1


@dataclass(frozen=True)
class PlatformStatus:
    """What the host knows about the platform: the last feedback and the health of the link.

    ``leg_lengths``/``pose`` are the last complete feedback (None before any; the pose is made from
    ``pose_values``, [x, y, z, roll, pitch, yaw] as the PoseFeedback frames carry them, when first asked);
    ``stale`` is True if no Status frame arrived within the driver's stale time; ``counter_gaps`` counts
    Status frames missed (by the rolling counter), ``malformed_frames`` frames of ours dropped for a bad
    length, checksum or content, ``send_errors`` frames the bus refused to send.
    """

    state: PlatformState | None
    fault: PlatformFault | int
    setpoint_clamped: bool
    leg_lengths: NDArray[np.float64] | None
    pose_values: tuple[float, ...] | None
    counter: int | None
    counter_gaps: int
    malformed_frames: int
    stale: bool
    feedback_age_s: float
    send_errors: int = 0

    @functools.cached_property
    def pose(self) -> Pose | None:
        """The platform pose in the base frame of ``pose_values`` (R = Rz(yaw) Ry(pitch) Rx(roll))."""
        if self.pose_values is None:
            return None
        x, y, z, roll, pitch, yaw = self.pose_values
        return vec3.pose((x, y, z), vec3.rpy_rows(roll, pitch, yaw))


@runtime_checkable
class StewartPlatform(Protocol):
    """The platform as the co-simulation sees it (ros2_control style: a hardware interface)."""

    rate_hz: float

    def enable(self) -> None:
        """Ask the controller to enable (takes effect with the next cycle)."""
        ...

    def disable(self) -> None:
        """Ask the controller to disable (also clears a latched stop or fault)."""
        ...

    def stop(self) -> None:
        """Stop: the controller holds the legs where they are, latched until disable()."""
        ...

    def set_pose(self, pose: Pose) -> None:
        """Set the platform pose setpoint (platform in base); must be in the workspace."""
        ...

    def set_leg_lengths(self, lengths: NDArray[np.float64]) -> None:
        """Set leg-length setpoints (m); each within the stroke."""
        ...

    def read_status(self) -> PlatformStatus:
        """The latest feedback and link health."""
        ...

    def close(self) -> None:
        """Stop any thread and release the bus."""
        ...
