"""The scenario schema: typed, validated configuration of one run (pydantic v2, unknown keys rejected).

Every key and default is listed in docs/engine.md. Defaults are the paper's: Table 1 for the controller
and the optimiser, §3.2 for the disturbance (A = 0.02 m, T = (3, 2.25, 4.5) s, psi = (pi/2, 0, pi)), §3.1
for the rates (arm 125 Hz, platform 33 Hz). The controller parameters mirror those of hil.control as plain
models, so the schema imports nothing from the packages it configures.
"""

from __future__ import annotations

import functools
import math
import string
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator
from pydantic_core import PydanticCustomError

from hil.engine.clock import seconds_to_ns
from hil.safety.faults import FaultSpec
from hil.safety.limits import SafetyConfig
from hil.scenario.disturbance import SinusoidOffset

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


def bad_key(key: str, expected: str, found: str) -> PydanticCustomError:
    """A cross-field error that names the key at fault (the loader appends it to the table's path)."""
    return PydanticCustomError(
        "hil_bad_key",
        "{key}: expected {expected}, found {found}",
        {"key": key, "expected": expected, "found": found},
    )


class _Config(BaseModel):
    """TOML gives typed values: no coercion (strict), no NaN/inf, no unknown keys, immutable."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)


# --- rig ---------------------------------------------------------------------------------------------------
class HardwareAddresses(_Config):
    """Where the real devices are. Defaults are the vendors' factory settings where there is one."""

    arm_host: str = Field(description="UR controller IP address (ur_rtde); no factory default")
    ft_host: str = Field("192.168.1.1", description="ATI Net F/T box IP (factory default)")
    ft_port: int = Field(49152, ge=1, le=65535, description="RDT UDP port")
    ft_calibration_port: int = Field(49151, ge=1, le=65535, description="calibration (READCALINFO) TCP port")
    can_interface: str = Field("socketcan", description="python-can interface of the platform bus")
    can_channel: str = Field("can0", description="python-can channel of the platform bus")
    can_bitrate: int = Field(1_000_000, gt=0, description="platform CAN bit rate, bit/s")
    gripper_port: str = Field(
        "/dev/ttyUSB0",
        description="Robotiq Modbus RTU serial port, or tcp://HOST:PORT for RTU frames over a TCP gateway",
    )
    gripper_slave: int = Field(9, ge=1, le=247, description="Robotiq Modbus slave id")
    camera_serial: str = Field(
        "", description="the camera for OpenCV: a device index ('0'), a device path or URL; empty: device 0"
    )


class RigConfig(_Config):
    """The [rig] table: the simulated rig (how its F/T and camera are simulated) or the hardware one (the
    devices' addresses)."""

    kind: Literal["sim", "hardware"] = "sim"
    hardware: HardwareAddresses | None = None
    ft_transport: Literal["rdt", "direct"] = Field(
        "rdt", description="sim: F/T readings over RDT on 127.0.0.1 (the real driver), or in-process"
    )
    camera: Literal["fast", "rendered"] = Field(
        "fast", description="sim: true tag pose + noise, or rendered frames + AprilTag detection"
    )

    @model_validator(mode="after")
    def _hardware_needs_addresses(self) -> RigConfig:
        if self.kind == "hardware" and self.hardware is None:
            raise bad_key(
                "hardware", "a [rig.hardware] table of device addresses with kind = 'hardware'", "none"
            )
        return self


# --- vehicle -----------------------------------------------------------------------------------------------
class VehicleConfig(_Config):
    """The vehicle emulated by the platform. Paths are relative to the scenario file."""

    kind: Literal["auv", "ground", "aerial", "fmu", "replay"] = "auv"
    params: str | None = Field(None, description="parameter set name; None: the kind's default")
    fmu: str | None = Field(None, description="kind = 'fmu': path of the FMU (FMI 2 or 3 co-simulation)")
    mapping: str | None = Field(None, description="kind = 'fmu': TOML mapping FMU variables to vehicle ports")
    log: str | None = Field(None, description="kind = 'replay': MCAP log to replay the vehicle pose from")
    topic: str = Field("/vehicle/pose", description="kind = 'replay': channel of the replayed pose")

    @model_validator(mode="after")
    def _fields_match_kind(self) -> VehicleConfig:
        if self.kind == "fmu" and self.fmu is None:
            raise bad_key("fmu", "the path of an .fmu file with kind = 'fmu'", "none")
        if self.kind == "replay" and self.log is None:
            raise bad_key("log", "the path of an MCAP log with kind = 'replay'", "none")
        for key in ("fmu", "mapping"):
            if self.kind != "fmu" and getattr(self, key) is not None:
                raise bad_key(
                    key, "no fmu or mapping unless kind = 'fmu'", f"{key} with kind = {self.kind!r}"
                )
        if self.kind != "replay" and self.log is not None:
            raise bad_key("log", "no log unless kind = 'replay'", f"log with kind = {self.kind!r}")
        return self


# --- task --------------------------------------------------------------------------------------------------
class _Task(_Config):
    contact_threshold_n: Positive = Field(2.0, description="f_th: |f| above it means contact (paper §3.2)")


class ValveTask(_Task):
    """Exp. 3: turn a rigid wheel valve of 0.1 m diameter through 0 -> pi/2 rad."""

    kind: Literal["valve"] = "valve"
    angle_rad: float = Field(math.pi / 2, ge=-2 * math.pi, le=2 * math.pi)
    diameter_m: Positive = 0.1
    turn_time_s: Positive = Field(10.0, description="duration of the quartic turning trajectory")


class PendulumTask(_Task):
    """Exp. 2: hold an 8 kg, 0.26 m pendulum 0.05 m from equilibrium; moved in 5 s, held 5 s."""

    kind: Literal["pendulum"] = "pendulum"
    mass_kg: Positive = 8.0
    length_m: Positive = 0.26
    offset_m: float = Field(0.05, gt=0, lt=0.26)
    move_s: Positive = 5.0
    hold_s: Positive = 5.0
    index_window_s: Positive = Field(2.0, description="tau~ is computed over the last index_window_s")


class HoldTask(_Task):
    """Exp. 1: keep the contact point still in the world while the base moves (the chicken-head task)."""

    kind: Literal["hold"] = "hold"


Task = Annotated[ValveTask | PendulumTask | HoldTask, Field(discriminator="kind")]


# --- disturbance -------------------------------------------------------------------------------------------
class DisturbanceConfig(_Config):
    """A world-frame position offset of the vehicle, unknown to the controller (paper §3.2).

    sinusoid: p_i(t) = A_i sin(2 pi t / T_i + psi_i), i in x, y, z; replay: offsets from a log channel.
    """

    kind: Literal["none", "sinusoid", "replay"] = "sinusoid"
    amplitude_m: Vec3 = Field(default_factory=lambda: [0.02, 0.02, 0.02])
    periods_s: Annotated[list[Positive], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [3.0, 2.25, 4.5]
    )
    phases_rad: Vec3 = Field(default_factory=lambda: [math.pi / 2, 0.0, math.pi])
    log: str | None = Field(None, description="kind = 'replay': MCAP log with the offsets")
    topic: str = "/disturbance"

    @field_validator("amplitude_m", mode="before")
    @classmethod
    def _broadcast_amplitude(cls, value: object) -> object:
        """One amplitude for the three axes, as in the paper, or one per axis."""
        if isinstance(value, int | float) and not isinstance(value, bool):
            return [float(value)] * 3
        return value

    @functools.cached_property
    def sinusoid(self) -> SinusoidOffset:
        """The sinusoid's callable, its parameters checked and converted once (the platform evaluates the
        offset every 33 Hz cycle). A cached property, not a pydantic private attribute: after the first call
        it is read from the instance's dict (~0.05 us), where a private attribute goes through the model's
        __getattr__ (~9 us)."""
        return SinusoidOffset(self.amplitude_m, self.periods_s, self.phases_rad)

    def offset(self, t_s: float | np.ndarray) -> np.ndarray:
        """The world-frame position offset at t_s (s): the sinusoid, or zeros for kind = 'none'.

        A replayed disturbance comes from its log (hil.log.read_scalars), not from here.
        """
        if self.kind == "sinusoid":
            return self.sinusoid(t_s)
        if self.kind == "none":
            return np.zeros(np.shape(t_s) + (3,))
        raise ValueError("a replayed disturbance is read from its log: hil.log.read_scalars(log, topic, xyz)")

    @model_validator(mode="after")
    def _replay_needs_log(self) -> DisturbanceConfig:
        if self.kind == "replay" and self.log is None:
            raise bad_key("log", "the path of an MCAP log with kind = 'replay'", "none")
        if self.kind != "replay" and self.log is not None:
            raise bad_key("log", "no log unless kind = 'replay'", f"log with kind = {self.kind!r}")
        return self


# --- control (Table 1) -------------------------------------------------------------------------------------
class ResetControlConfig(_Config):
    """PI + reset, paper eq. (2)-(3), Table 1. h is not in Table 1: the §2.2 example's value."""

    kp: NonNegative = 20.0
    ip: NonNegative = 2.0
    dr: float = Field(0.7, ge=0, le=1, description="reset ratio d_r")
    ko: NonNegative = 2.0
    io: NonNegative = 1.0
    gamma: Positive = Field(1e-4, description="reset band half-width (eq. 3)")
    h: NonNegative = Field(0.016, description="reset band h, s (eq. 3): the loop's dead time, two arm ticks")
    reset: bool = Field(True, description="false: plain PI (Exp. 1 baseline)")


class AdmittanceConfig(_Config):
    """Admittance, paper eq. (4), Table 1: position (mp, dp, kp) and orientation (mo, do, ko)."""

    mp: Positive = 2.0
    dp: NonNegative = 350.0
    kp: NonNegative = 250.0
    mo: Positive = 0.2
    do: NonNegative = 7.0
    ko: NonNegative = 0.0


class FdcConfig(_Config):
    """Forward dynamics control, paper eq. (5)-(6), Table 1; virtual model after FZI cartesian_controllers."""

    kp: NonNegative = 50.0
    ko: NonNegative = 5.0
    dp: NonNegative = 0.02
    do: NonNegative = 0.02
    b_max: NonNegative = 1.25
    a: float = Field(0.02, gt=0, le=1, description="delta-function width, 0.01..0.03 in Fig. 5")
    iterations: int = Field(10, ge=1, le=100)
    internal_dt: Positive = 0.02
    link_mass: Positive = 0.1


class ControlConfig(_Config):
    """The [control] table: the arm controller's reset PI, admittance and FDC parameters and the force
    reference f_r (paper §2.2, Table 1)."""

    reset: ResetControlConfig = ResetControlConfig()
    admittance: AdmittanceConfig = AdmittanceConfig()
    fdc: FdcConfig = FdcConfig()
    force_reference_n: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="f_r (force part)")


# --- optimisation (Table 1, PSO) ---------------------------------------------------------------------------
class OptimiseConfig(_Config):
    """Where to put the vehicle: constrained PSO (Alg. 1) over a ball of radius_m, Table 1 constants."""

    dims: Literal[0, 2, 3] = Field(3, description="0: fixed base; 2: x, y (ground); 3: x, y, z")
    radius_m: Positive = 0.15
    l_max: int = Field(100, ge=1, description="iterations")
    n_pop: int = Field(50, ge=1, description="particles")
    omega: NonNegative = 0.5
    eps1: NonNegative = 2.0
    eps2: NonNegative = 2.0
    fw: NonNegative = 1.0
    vw: NonNegative = 1.0
    latency_s: float = Field(
        2.0, gt=0, le=60, description="sim time from first contact to the optimiser's result (offloaded)"
    )
    tighten: bool = Field(
        True, description="shrink the feasible set by the disturbance's envelope (hil.planning.robust)"
    )


# --- timing ------------------------------------------------------------------------------------------------
class TimingConfig(_Config):
    """Rates (paper §3.1) and transport delays. Latencies are our estimates, see docs/engine.md."""

    arm_hz: Positive = 125.0
    vehicle_hz: Positive = 33.0
    camera_hz: Positive = 30.0
    world_hz: float = Field(1000.0, ge=1000.0, description="simulated world, >= 1 kHz")
    camera_latency_s: float = Field(0.05, ge=0, le=1)
    can_latency_s: float = Field(0.001, ge=0, le=1)
    rtf: Positive = Field(1.0, description="real-time factor target of a real-time run")

    @property
    def camera_latency_ns(self) -> int:
        """camera_latency_s in integer ns (the engine's time unit)."""
        return seconds_to_ns(self.camera_latency_s)

    @property
    def can_latency_ns(self) -> int:
        """can_latency_s in integer ns (the engine's time unit)."""
        return seconds_to_ns(self.can_latency_s)


# --- log ---------------------------------------------------------------------------------------------------
_TEMPLATE_FIELDS = {"name", "time", "seed"}


class LogConfig(_Config):
    """The [log] table: where the run's MCAP log goes (a template) and whether the run is also served live."""

    path: str = Field("runs/{name}-{time}.mcap", description="fields: {name}, {time} (UTC), {seed}")
    live: bool = Field(False, description="also serve the run over the Foxglove WebSocket protocol")
    live_port: int = Field(8765, ge=0, le=65535, description="0: any free port")

    @field_validator("path")
    @classmethod
    def _known_fields(cls, value: str) -> str:
        expected = "a path template using only {name}, {time} and {seed}"
        try:
            fields = {f for _, f, _, _ in string.Formatter().parse(value) if f is not None}
        except ValueError as exc:
            raise PydanticCustomError(
                "hil_expected", "", {"expected": expected, "found": f"{value!r} ({exc})"}
            ) from None
        unknown = fields - _TEMPLATE_FIELDS
        if unknown:
            found = f"{value!r} with {', '.join('{' + f + '}' for f in sorted(unknown))}"
            raise PydanticCustomError("hil_expected", "", {"expected": expected, "found": found})
        return value


# --- the scenario ------------------------------------------------------------------------------------------
class Scenario(_Config):
    """One run: what rig, which vehicle, which task, disturbed how, controlled how, for how long."""

    name: str = Field(pattern=r"^[a-z0-9][a-z0-9_-]*$", max_length=64)
    description: str = ""
    duration_s: float = Field(20.0, gt=0, le=86_400)
    seed: int = Field(1, ge=0, lt=2**32)
    realtime: bool = False
    rig: RigConfig = RigConfig()
    vehicle: VehicleConfig = VehicleConfig()
    task: Task = ValveTask()
    disturbance: DisturbanceConfig = DisturbanceConfig()
    control: ControlConfig = ControlConfig()
    optimise: OptimiseConfig = OptimiseConfig()
    timing: TimingConfig = TimingConfig()
    log: LogConfig = LogConfig()
    safety: SafetyConfig = SafetyConfig()
    faults: list[FaultSpec] = Field(default_factory=list, description="injected faults ([[faults]])")

    _source_path: Path | None = PrivateAttr(default=None)
    _source_text: str = PrivateAttr(default="")

    @property
    def duration_ns(self) -> int:
        """The run's duration on the engine's integer-ns clock (converted once, here)."""
        return seconds_to_ns(self.duration_s)

    @property
    def source_path(self) -> Path | None:
        """The file the scenario was read from (None if built in code)."""
        return self._source_path

    @property
    def source_text(self) -> str:
        """The scenario file's text, for the log's attachment."""
        return self._source_text

    def log_path(self, now: datetime | None = None) -> Path:
        """The log path with {name}, {time} (UTC, YYYYmmdd-HHMMSS) and {seed} filled in."""
        now = now or datetime.now(UTC)
        return Path(self.log.path.format(name=self.name, time=now.strftime("%Y%m%d-%H%M%S"), seed=self.seed))
