"""The force/torque sensor's hardware interface: one Protocol, the Net F/T driver and a simulated sensor.

The driver (:class:`rig.ft_sensor.driver.NetFtDriver`) implements :class:`ForceTorqueSensor`; the simulated
twin (:class:`rig.ft_sensor.simulated.SimulatedNetFt`) is a Net F/T on 127.0.0.1 speaking RDT, so the same
driver reads the simulated and the real sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


class FtSample(NamedTuple):
    """One reading: wrench [Fx, Fy, Fz, Tx, Ty, Tz] in N and N m in the sensor frame, with its sequence
    numbers, the sensor status word (0 = healthy) and the host time it was received (s, driver clock).

    A named tuple (immutable, fields by name): the driver makes one per record, at the sensor rate."""

    wrench: NDArray[np.float64]
    rdt_sequence: int
    ft_sequence: int
    status: int
    received_s: float


@dataclass(frozen=True)
class StreamStats:
    """Link health: records taken, records missing by rdt_sequence (not seen late), records that arrived
    late or twice (dropped), and datagrams that were not RDT records (dropped)."""

    received: int
    lost: int
    out_of_order: int
    malformed: int


@runtime_checkable
class ForceTorqueSensor(Protocol):
    """A 6-axis F/T sensor streaming at the arm's 125 Hz or faster."""

    def start(self) -> None:
        """Start streaming."""
        ...

    def read(self) -> NDArray[np.float64]:
        """The newest wrench [f; tau] (N, N m, sensor frame)."""
        ...

    def read_sample(self) -> FtSample:
        """The newest reading with its sequence numbers and status."""
        ...

    def bias(self) -> None:
        """Tare the sensor: subsequent readings are relative to the current load."""
        ...

    def stats(self) -> StreamStats:
        """The stream's counters: received, lost, out of order, malformed."""
        ...

    def close(self) -> None:
        """Stop streaming and release the connection."""
        ...
