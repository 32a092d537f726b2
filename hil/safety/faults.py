"""Fault injection from the scenario: what fails, when ([start_s, end_s) of sim time), how badly.

The scenario's ``[[faults]]`` array of tables is a list of :data:`FaultSpec` (discriminated by ``kind``);
:class:`FaultSchedule` answers which are active at a time and gives each fault its own seeded random
generator (numpy PCG64 seeded with (scenario seed, fault index)), so runs are reproducible and adding a fault
does not change the draws of the others.

The injectors (hil.safety.inject) act where the fault happens, on the real protocol where the rig has one:

- :class:`ImpairedCanBus` - a python-can bus wrapper on the host's side of the platform bus: drops or delays
  frames (``can_loss``, ``can_delay``) in either direction;
- :class:`LossyUdpRelay` - a UDP relay on 127.0.0.1 between a client and a UDP device (the Net F/T's RDT
  stream: ``ft_loss``; a MAVLink link: ``mavlink_loss``) that drops datagrams;
- :class:`DroppingCamera` - a rig.camera Camera whose frames are lost (``camera_dropout``);
- :class:`FailingVehicle` - a VehicleModel whose step raises :class:`FmuStepError` as a failing FMU doStep
  does (``fmu_error``);
- :class:`StuckLegs` - holds platform legs on the simulated controller's ``stuck_legs`` hook (``stuck_leg``);
- :class:`SignalFaults` - value faults on named signals (``nan``, ``noise_spike``), and the same losses at
  the value level (:meth:`SignalFaults.drops`) for a run that does not go through the device protocols.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from hil.engine.clock import NS_PER_S
from hil.safety.limits import NonNegative, StrictConfig, _expected

Rate = Annotated[float, Field(gt=0, le=1, description="fraction of samples lost, (0, 1]")]
#: The signals value faults (nan, noise_spike) act on; the supervisor's names (hil.safety.supervisor.SIGNALS).
FaultSignal = Literal[
    "wrench", "wrench_ft", "q", "qd", "tau", "base_motion", "platform_legs", "vehicle_position"
]
Direction = Literal["both", "command", "feedback"]


class _Fault(StrictConfig):
    start_s: NonNegative = Field(0.0, description="window start, s of sim time")
    end_s: float | None = Field(
        None, gt=0, description="window end (excluded), s; None: to the end of the run"
    )

    @field_validator("end_s")
    @classmethod
    def _after_start(cls, end_s: float | None, info: ValidationInfo) -> float | None:
        start_s = info.data.get("start_s")
        if end_s is not None and start_s is not None and not end_s > start_s:
            raise _expected(f"a number > start_s = {start_s:g}", f"{end_s:g}")
        return end_s

    @property
    def start_ns(self) -> int:
        return round(self.start_s * NS_PER_S)

    @property
    def end_ns(self) -> int | None:
        return None if self.end_s is None else round(self.end_s * NS_PER_S)

    def active(self, t_ns: int) -> bool:
        """True within [start_s, end_s)."""
        end = self.end_ns
        return self.start_ns <= t_ns and (end is None or t_ns < end)


class FtLoss(_Fault):
    """F/T records lost on the RDT link (UDP), each with probability ``rate``."""

    kind: Literal["ft_loss"] = "ft_loss"
    rate: Rate = 1.0


class CameraDropout(_Fault):
    """Camera frames lost (no tag measurement), each with probability ``rate``."""

    kind: Literal["camera_dropout"] = "camera_dropout"
    rate: Rate = 1.0


class CanLoss(_Fault):
    """Platform CAN frames lost, each with probability ``rate``: host commands, feedback or both."""

    kind: Literal["can_loss"] = "can_loss"
    rate: Rate = 1.0
    direction: Direction = "both"


class CanDelay(_Fault):
    """Platform CAN frames delayed by ``delay_s`` (order kept)."""

    kind: Literal["can_delay"] = "can_delay"
    delay_s: float = Field(0.1, gt=0, le=10, description="added delay, s")
    direction: Direction = "both"


class MavlinkLoss(_Fault):
    """MAVLink datagrams lost (heartbeats included), each with probability ``rate``."""

    kind: Literal["mavlink_loss"] = "mavlink_loss"
    rate: Rate = 1.0


class NoiseSpike(_Fault):
    """Spikes of +-``magnitude`` (the signal's unit) added to one component of ``signal`` (``axis``, or a
    random one) in each sample with probability ``rate``."""

    kind: Literal["noise_spike"] = "noise_spike"
    signal: FaultSignal = "wrench"
    magnitude: float = Field(100.0, gt=0, description="spike size, in the signal's unit")
    axis: int | None = Field(None, ge=0, le=5, description="component spiked; None: a random one")
    rate: Rate = 1.0


class NanReading(_Fault):
    """Every component of ``signal`` reads NaN."""

    kind: Literal["nan"] = "nan"
    signal: FaultSignal = "wrench"


class FmuError(_Fault):
    """The vehicle model's step (FMU doStep) fails."""

    kind: Literal["fmu_error"] = "fmu_error"


class StuckLeg(_Fault):
    """Platform leg ``leg`` (1..6) stops moving: its actuator holds its length."""

    kind: Literal["stuck_leg"] = "stuck_leg"
    leg: int = Field(1, ge=1, le=6, description="leg number, 1..6 (rig/stewart: leg i joins B_i to P_i)")


FaultSpec = Annotated[
    FtLoss | CameraDropout | CanLoss | CanDelay | MavlinkLoss | NoiseSpike | NanReading | FmuError | StuckLeg,
    Field(discriminator="kind"),
]
FAULT_KINDS: tuple[str, ...] = (
    "ft_loss",
    "camera_dropout",
    "can_loss",
    "can_delay",
    "mavlink_loss",
    "noise_spike",
    "nan",
    "fmu_error",
    "stuck_leg",
)


class FaultSchedule:
    """The run's faults, with a seeded generator per fault (``seed``: the scenario's)."""

    def __init__(self, faults: Sequence[Any] = (), seed: int = 0) -> None:
        self.faults: tuple[Any, ...] = tuple(faults)
        for f in self.faults:
            if getattr(f, "kind", None) not in FAULT_KINDS:
                raise ValueError(f"faults: not a FaultSpec: {f!r}")
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Restart every fault's random generator (the same draws again)."""
        self._rngs = [np.random.default_rng([self.seed, i]) for i in range(len(self.faults))]

    def active(self, t_ns: int) -> list[Any]:
        """The faults whose window contains ``t_ns``."""
        return [f for f in self.faults if f.active(t_ns)]

    def rng(self, index: int) -> np.random.Generator:
        """The random generator of fault ``index`` (its position in the list)."""
        return self._rngs[index]

    def active_indexed(self, t_ns: int, kinds: tuple[str, ...]) -> list[tuple[int, Any]]:
        """(index, fault) of the active faults of the given kinds."""
        return [(i, f) for i, f in enumerate(self.faults) if f.kind in kinds and f.active(t_ns)]

    def lose(self, t_ns: int, kind: str, direction: str | None = None) -> bool:
        """Whether one sample of a stream subject to ``kind`` losses is lost at ``t_ns`` (draws once per
        active fault of that kind, in its own generator)."""
        lost = False
        for i, f in self.active_indexed(t_ns, (kind,)):
            if direction is not None and f.direction not in ("both", direction):
                continue
            if f.rate >= 1.0 or self._rngs[i].random() < f.rate:
                lost = True
        return lost

    def delay_ns(self, t_ns: int, direction: str) -> int:
        """The CAN delay in force at ``t_ns`` for ``direction`` (the largest of the active can_delay)."""
        delays = [
            round(f.delay_s * NS_PER_S)
            for _, f in self.active_indexed(t_ns, ("can_delay",))
            if f.direction in ("both", direction)
        ]
        return max(delays, default=0)

    def fmu_error(self, t_ns: int) -> bool:
        """Whether an ``fmu_error`` fault is active at ``t_ns`` (the vehicle's step then fails)."""
        return bool(self.active_indexed(t_ns, ("fmu_error",)))

    def stuck_legs(self, t_ns: int) -> set[int]:
        """0-based indices of the legs stuck at ``t_ns``."""
        return {f.leg - 1 for _, f in self.active_indexed(t_ns, ("stuck_leg",))}


def first_fault_ns(faults: Sequence[Any]) -> int | None:
    """The start of the earliest fault window (ns), None without faults."""
    starts = [f.start_ns for f in faults]
    return min(starts) if starts else None
