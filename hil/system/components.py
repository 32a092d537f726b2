"""Engine components (hil.engine.Component) adapting the library objects of the simulated rig.

Each class wraps one library object and does only the conversion between its API and the engine's ports.
Conventions are converted here, once (docs/engine.md "Wiring of hil run"):

- the world's sensor truths are read through the world object at the sensor's own tick (the sensor is
  stepped after the world at the same instant: an ordering connection from ``world.joints`` to its
  ``sync`` input), exactly as the sensor twins are designed (``SimulatedNetFt(wrench_source)``,
  ``FastCamera(platform_pose)``);
- the camera's displacement (nominal-platform axes) becomes the arm_base's own p_v in the estimator;
- the planner's base offset (nominal arm_base axes, rig.planning's convention) becomes a world-axes
  vehicle displacement in the planner;
- the disturbance (a world position offset unknown to the controller) is added to the vehicle pose in the
  platform component, before motion cueing.

A built system runs once: the components hold the state of one run (``reset`` is a no-op).
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from hil.control.arm_controller import ArmCommand, ArmController, ArmInputs
from hil.engine import NS_PER_S, Component
from hil.estimation.kalman import BaseMotionFilter
from hil.frames import Pose
from hil.planning.manipulability import DirectionalWeights, directional_index, index_total
from hil.planning.optimize import OptimizationResult, build_problem, optimize_base
from hil.planning.pso import PsoParams
from hil.planning.robust import DisturbanceEnvelope
from hil.planning.spline import QuarticSplinePath, quartic_progress
from hil.safety.faults import FaultSchedule
from hil.safety.inject import LossyUdpRelay, SignalFaults, StuckLegs
from hil.safety.supervisor import SafeStopHold
from rig import vec3
from rig.camera.interface import TagMeasurement
from rig.ft_sensor.driver import NetFtDriver
from rig.ft_sensor.simulated import SimulatedNetFt
from rig.objects import ContactDetector
from rig.stewart.cueing import MotionCueing
from rig.stewart.driver import CanStewartPlatform
from rig.stewart.geometry import rows_to_rpy, rpy_to_rows
from rig.stewart.simulated import SimulatedStewartController
from rig.world import FollowedPlatform, World
from vehicle_models.base import VehicleInputs, VehicleModel

Vec = np.ndarray


def _dt(rate_hz: float) -> float:
    return 1.0 / rate_hz


# --- the simulated rig -------------------------------------------------------------------------------------
class WorldComponent(Component):
    """The world physics (rig.world.World) at ``rate_hz`` (>= 1 kHz).

    At tick t it advances the physics from the previous tick to t with the inputs applied so far, then
    applies the inputs that arrived (a new servo set point, a new platform target): inputs act from t on.
    Input ``command`` (ArmCommand, over a feedback connection from the arm controller) is sent to the arm's
    servo once per new sample (servoJ interpolates each set point over its servo time). Input ``platform``
    (world -> platform top, from the platform component over the CAN-latency connection) is the
    FollowedPlatform's target: held, or with ``platform_period_s`` ramped to over one period from the set
    point held at its arrival (`FollowedPlatform.ramp_to`, evaluated by the world's core at every sub-step).
    Output ``joints`` = (q, qd) measured at t; the other sensors read the world at their own ticks, ordered
    after this step by a connection from ``joints``.

    Batchable (hil.engine, docs/engine.md "Batched advance"): between the ticks where another component
    reads or writes it, the world is advanced over several of its ticks in one ``World.advance_to``; with
    the inputs held, the ticks after the first apply nothing, and when the tick period is a whole number of
    physics sub-steps one call does the same sub-steps as one call per tick.
    """

    def __init__(self, world: World, rate_hz: float, platform_period_s: float | None = None) -> None:
        super().__init__(
            "world",
            rate_hz=rate_hz,
            inputs={"command": None, "platform": None, "stop_arm": False},
            outputs={"joints": (world.arm.q, world.arm.qd)},
            batchable=True,
        )
        assert self.rate is not None
        period = Fraction(NS_PER_S) / Fraction(rate_hz)
        # ticks on a grid of whole sub-steps: advance_to over many ticks splits the span the same way
        substep_ns = max(1, round(world.max_step * NS_PER_S))  # as World.advance_to splits a span
        self._whole_substeps = period.denominator == 1 and period.numerator % substep_ns == 0
        self.world = world
        self._command: ArmCommand | None = None
        self._platform: Pose | None = None
        self._period_ns = round(platform_period_s * 1e9) if platform_period_s else None
        self._followed = isinstance(world.platform, FollowedPlatform)
        self._safe_stop = SafeStopHold()
        self._stopped = False

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The physics advanced to ``t_ns``, then the arm command (or the safe stop) and the platform target
        that arrived applied; outputs the joints (q, qd)."""
        self._tick(t_ns, inputs)
        arm = self.world.arm
        return {"joints": (arm.q, arm.qd)}  # SimulatedArm.q and qd are copies

    def _tick(self, t_ns: int, inputs: dict[str, Any]) -> None:
        """The tick at t_ns: the physics advanced to t_ns, then the inputs that arrived applied."""
        world = self.world
        arm = world.arm
        if t_ns > world.t_ns:
            world.advance_to(t_ns)
        if self._arm_input_new(inputs):
            if inputs["stop_arm"]:  # the safe stop (hil.safety): servo to the joints measured at the stop
                self._stopped = True
                q, qd = self._safe_stop.arm(True, arm.q, arm.q, arm.qd)
                arm.servo(q, qd)
            else:
                self._command = command = inputs["command"]
                arm.servo(command.q, command.qd)
        if self._target_new(inputs):
            self._platform = target = inputs["platform"]
            if self._period_ns is None:
                world.platform.set_target(target)
            else:
                world.platform.ramp_to(target, t_ns, self._period_ns)

    def _arm_input_new(self, inputs: dict[str, Any]) -> bool:
        """Whether the arm's inputs change what it servos to: the first tick of a safe stop (which overrides
        any command), else a new set point."""
        if inputs["stop_arm"]:
            return not self._stopped
        command = inputs["command"]
        return command is not None and command is not self._command

    def _target_new(self, inputs: dict[str, Any]) -> bool:
        """Whether a new platform target arrived for the followed platform."""
        target = inputs["platform"]
        return self._followed and target is not None and target is not self._platform

    def _applies(self, inputs: dict[str, Any]) -> bool:
        """Whether a tick with these inputs would apply any of them (a new set point, target or stop)."""
        return self._arm_input_new(inputs) or self._target_new(inputs)

    def advance(self, t_from_ns: int, t_to_ns: int, ticks: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The ticks t_from_ns .. t_to_ns with the inputs held: the first applies them (as ``step``), the
        others only advance the physics (their inputs are the ones already applied). On the sub-step grid
        a span whose first tick applies nothing is one ``advance_to`` from the world's time to t_to_ns: the
        same sub-steps as to t_from_ns and on."""
        world = self.world
        if self._whole_substeps:
            if self._applies(inputs):
                self._tick(t_from_ns, inputs)
            world.advance_to(t_to_ns)
        else:  # tick by tick: each tick's span is split into sub-steps of its own
            self._tick(t_from_ns, inputs)
            assert self.rate is not None
            k = self.rate.ticks_before(t_from_ns)
            for j in range(1, ticks):
                world.advance_to(self.rate.time_ns(k + j))
        arm = world.arm
        return {"joints": (arm.q, arm.qd)}


class FtSensorComponent(Component):
    """The F/T sensor at ``rate_hz`` (125 Hz): the world's ideal reading through the Net F/T model.

    ``transport = "rdt"`` (default): the simulated Net F/T (rig.ft_sensor.simulated) streams RDT records over
    UDP on 127.0.0.1 and the real driver (NetFtDriver) reads them, stepped deterministically (one record per
    tick: ``sensor.step(dt); driver.poll()``; loopback UDP delivers within ``sendto``). ``"direct"``: the same
    sensor model (bias, drift, noise; same random stream) in-process, without the wire and the count
    quantisation. Output ``wrench`` (6, ft_sensor axes, N and N m).
    """

    def __init__(
        self,
        world: World,
        rate_hz: float,
        transport: str = "rdt",
        seed: int = 0,
        faults: FaultSchedule | None = None,
    ) -> None:
        if transport not in ("rdt", "direct"):
            raise ValueError(f"transport must be 'rdt' or 'direct', got {transport!r}")
        super().__init__(
            "ft", rate_hz=rate_hz, inputs={"sync": None}, outputs={"wrench": np.zeros(6), "stamp": None}
        )
        self.world = world
        self.transport = transport
        self._truth = np.zeros(6)
        self.sensor = SimulatedNetFt(lambda t: self._truth, rate_hz=rate_hz, seed=seed)
        self.faults = faults or FaultSchedule()
        kinds = {f.kind for f in self.faults.faults}
        self._values = SignalFaults(self.faults)
        # value faults (NaN, spikes) applied only when the run has any: SignalFaults.apply copies the signals
        self._value_faults = bool(kinds & {"nan", "noise_spike"})
        self.driver: NetFtDriver | None = None
        self.relay: LossyUdpRelay | None = None
        if transport == "rdt":
            address = ("127.0.0.1", self.sensor.port)
            if "ft_loss" in kinds:  # fault injection on the wire: the driver talks to a lossy UDP relay
                self.relay = LossyUdpRelay(address, self.faults, "ft_loss")
                address = (self.relay.host, self.relay.port)
            self.driver = NetFtDriver(*address, calibration=self.sensor.calibration)
            self.driver.start()
        self._received = 0
        self._dt = _dt(rate_hz)

    @property
    def bias(self) -> Vec:
        """The sensor's bias (its calibration offset, known to the controller)."""
        return self.sensor.bias_offset.copy()

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """Output ``stamp``: t when a new reading arrived (the safety watchdog's F/T stream)."""
        self._truth = self.world.ft_wrench()
        driver = self.driver
        if driver is None:
            if self._values.drops("ft", t_ns):
                return {}
            wrench = self.sensor.raw_reading(t_ns / NS_PER_S)
        else:
            relay = self.relay
            sensor = self.sensor
            if relay is not None:
                relay.pump(t_ns)
            sent = sensor.records_sent
            sensor.step(self._dt)  # the twin sends this tick's record (loopback: delivered by sendto)
            if relay is not None:
                relay.pump(t_ns)
                driver.poll()
            else:
                # Straight from the twin, its datagrams are all waiting when sendto returns: take that many,
                # without poll(2)'s question whether another waits. Anything else on the socket (fewer
                # taken, or not all of them new records) and the driver takes all there is.
                sent = sensor.records_sent - sent
                if driver.poll(sent) != sent or driver.received - self._received != sent:
                    driver.poll()
            received = driver.received
            if received == self._received:  # nothing new (lost, or not there): hold the last reading
                return {}
            self._received = received
            latest = driver.latest
            assert latest is not None
            wrench = latest.wrench  # the driver's new array of this record (it never writes one it made)
        if self._value_faults:
            wrench = self._values.apply(t_ns, {"wrench_ft": wrench})["wrench_ft"]
        return {"wrench": wrench, "stamp": t_ns}

    def close(self) -> None:
        """Close the driver, the relay and the sensor twin."""
        if self.driver is not None:
            self.driver.close()
        if self.relay is not None:
            self.relay.close()
        self.sensor.close()


class CameraComponent(Component):
    """The camera on the platform at its rate (30 Hz): a rig.camera Camera (FastCamera or RenderedCamera)
    capturing the world at t. Output ``measurement`` (TagMeasurement) only when the tag was seen; its
    connection to the estimator carries the camera latency."""

    def __init__(self, camera: Any) -> None:
        outputs = {"measurement": None, "stamp": None}
        super().__init__("camera", rate_hz=camera.rate_hz, inputs={"sync": None}, outputs=outputs)
        self.camera = camera

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """A frame captured at ``t_ns``: the measurement and its capture stamp; nothing if the tag is not
        seen."""
        measurement = self.camera.capture(t_ns)
        if measurement is None:
            return {}
        return {"measurement": measurement, "stamp": measurement.t_capture_ns}

    def close(self) -> None:
        """Close the camera."""
        self.camera.close()


class EstimatorComponent(Component):
    """The base-motion Kalman filter (hil.estimation) at the arm rate.

    Fuses each new (delayed) camera measurement at its capture time and predicts to t. Output
    ``base_motion``: p_v of the arm_base in its own nominal axes (6: xyz, rpy) — the camera's
    nominal-platform displacement converted once here (rig.camera.frames.displacement_in_frame).
    Output ``tag``: the measurement fused at this tick (for the log).
    """

    def __init__(
        self, kf: BaseMotionFilter, rate_hz: float, arm_mount: Pose, start: Vec | None = None
    ) -> None:
        super().__init__(
            "estimator",
            rate_hz=rate_hz,
            inputs={"measurement": None},
            outputs={"base_motion": np.zeros(6), "tag": None},
        )
        self.kf = kf
        self.arm_mount = arm_mount
        # the mount's floats for _in_arm_base: F_R (row-major), F_R^T, F_p
        R_f = arm_mount.rotation
        self._mount = (*vec3.mat(R_f), *vec3.mat(R_f.T), *vec3.vec(arm_mount.position))
        self._last: TagMeasurement | None = None
        kf.reset(0, start)  # the platform's start displacement (measured before the run)

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """A new camera measurement fused at its capture time; outputs the base motion predicted at ``t_ns``
        (arm_base frame), and the tag measurement on the tick it was fused."""
        m = inputs["measurement"]
        if m is not None and m is not self._last:
            self._last = m
            self.kf.update(m.t_capture_ns, m.displacement_vector())
            return {"tag": m, "base_motion": self._in_arm_base(self.kf.predict_position(t_ns))}
        return {"base_motion": self._in_arm_base(self.kf.predict_position(t_ns))}

    def _in_arm_base(self, d: Sequence[float]) -> Vec:
        """rig.camera.frames.displacement_in_frame (F^-1 D F for the fixed mount F) of the displacement d (6:
        xyz, rpy), on floats: scipy's Rotation cost ~1 ms a tick here, numpy's per-call cost on 3-vectors most
        of the rest (tested equal).

        R = F_R^T R_d F_R and p = F_R^T (R_d F_p + d_p - F_p), the products of rig.vec3.mm / mv written out
        with their operations in their order (the same numbers), and of R only the five entries that
        rig.stewart.geometry.rows_to_rpy reads off a rotation away from gimbal lock (all nine at it)."""
        f0, f1, f2, f3, f4, f5, f6, f7, f8, t0, t1, t2, t3, t4, t5, t6, t7, t8, px, py, pz = self._mount
        x, y, z, roll, pitch, yaw = d
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = rpy_to_rows(roll, pitch, yaw)
        # M = R_d F_R (vec3.mm), column by column
        m0, m3, m6 = r0 * f0 + r1 * f3 + r2 * f6, r3 * f0 + r4 * f3 + r5 * f6, r6 * f0 + r7 * f3 + r8 * f6
        m1, m4, m7 = r0 * f1 + r1 * f4 + r2 * f7, r3 * f1 + r4 * f4 + r5 * f7, r6 * f1 + r7 * f4 + r8 * f7
        m2, m5, m8 = r0 * f2 + r1 * f5 + r2 * f8, r3 * f2 + r4 * f5 + r5 * f8, r6 * f2 + r7 * f5 + r8 * f8
        # v = R_d F_p + d_p - F_p (vec3.mv, add, sub); p = F_R^T v (vec3.mv)
        vx = r0 * px + r1 * py + r2 * pz + x - px
        vy = r3 * px + r4 * py + r5 * pz + y - py
        vz = r6 * px + r7 * py + r8 * pz + z - pz
        R0 = t0 * m0 + t1 * m3 + t2 * m6
        R3 = t3 * m0 + t4 * m3 + t5 * m6
        R6 = t6 * m0 + t7 * m3 + t8 * m6
        R7 = t6 * m1 + t7 * m4 + t8 * m7
        R8 = t6 * m2 + t7 * m5 + t8 * m8
        cos_pitch = math.hypot(R0, R3)
        if cos_pitch > 1e-12:  # rows_to_rpy, its regular branch
            rpy = (math.atan2(R7, R8), math.atan2(-R6, cos_pitch), math.atan2(R3, R0))
        else:  # gimbal lock: rows_to_rpy of the whole R
            R1, R4 = t0 * m1 + t1 * m4 + t2 * m7, t3 * m1 + t4 * m4 + t5 * m7
            rpy = rows_to_rpy((R0, R1, math.nan, R3, R4, math.nan, R6, R7, R8))  # R2, R5: not read
        return np.array(
            [t0 * vx + t1 * vy + t2 * vz, t3 * vx + t4 * vy + t5 * vz, t6 * vx + t7 * vy + t8 * vz, *rpy]
        )


class ArmControllerComponent(Component):
    """The 125 Hz arm controller (hil.control.ArmController): joints, raw F/T, p_v and the task reference in;
    ``command`` (ArmCommand, to the world over a feedback connection) and ``f_m`` (the compensated wrench in
    the task frame) out. A reference is passed to the controller once per new sample."""

    def __init__(self, controller: ArmController, rate_hz: float) -> None:
        super().__init__(
            "arm",
            rate_hz=rate_hz,
            inputs={"joints": None, "wrench": None, "base_motion": None, "reference": None},
            outputs={"command": None, "f_m": np.zeros(6), "fault": None, "integral": np.full(3, np.nan)},
        )
        self.controller = controller
        axes = np.flatnonzero(np.asarray(controller.params.velocity_axes) > 0.0).tolist()
        # which of the reset PI's integrator states are the position axes x, y, z (task frame): an
        # itemgetter over the states with a NaN appended (the slot of an axis without a PI channel)
        n_states = controller.reset_pi.n_axes
        slots = [axes.index(a) if a in axes else n_states for a in range(3)]
        self._integral_of = operator.itemgetter(*slots)
        self._reference: Pose | None = None
        self._fault: str | None = None

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """One control tick (ArmController.step): the arm command from the joints, the F/T wrench, the base
        motion estimate and the reference."""
        q, qd = inputs["joints"]
        reference = inputs["reference"]
        new_reference = None
        if reference is not None and reference is not self._reference:
            self._reference = new_reference = reference
        command = self.controller.step(
            ArmInputs(t_ns / NS_PER_S, q, qd, inputs["wrench"], inputs["base_motion"], new_reference)
        )
        out: dict[str, Any] = {
            "command": command,
            "f_m": self.controller.f_m,  # a new array each good tick, never written into: no copy
            "integral": self.position_integral(),
        }
        if command.fault != self._fault:
            self._fault = command.fault
            if command.fault is not None:
                out["fault"] = command.fault
        return out

    def position_integral(self) -> Vec:
        """The reset PI's position integrator states (task axes x, y, z; NaN on a force-controlled axis,
        which has no PI): eq. (2)-(3)'s x on the position channels."""
        x = self.controller.reset_pi.integral_values()  # the list of floats (no array per tick)
        return np.array(self._integral_of([*x, math.nan]))


# --- the vehicle and the platform --------------------------------------------------------------------------
class VehicleComponent(Component):
    """The vehicle model (vehicle_models.VehicleModel) at its rate (33 Hz).

    Inputs: ``setpoint`` (world pose from the vehicle path; None holds); ``sync`` orders it after the world,
    whose arm gives f_b (paper eq. (14)'s input: the arm's wrench on its base, arm_base axes, from
    ArmModel.base_wrench via SimulatedArm.base_wrench; the vehicle adapter maps it into the vehicle frame).
    No external wrench: the scenario's disturbance is a position offset applied in the platform component.
    Outputs ``pose`` (world, z-up) and ``arm_wrench`` (f_b).
    """

    def __init__(self, vehicle: VehicleModel, start: Pose, base_wrench: Callable[[], Vec]) -> None:
        super().__init__(
            "vehicle",
            rate_hz=vehicle.rate_hz,
            inputs={"setpoint": None, "sync": None, "hold": False},
            outputs={"pose": start, "arm_wrench": np.zeros(6), "fault": None, "stamp": 0, "fmu_error": None},
        )
        self.vehicle = vehicle
        self.start = start
        self._fault: str | None = None
        # a link-monitored vehicle (aerial) has a ``fault`` from its construction on; asked once here, not
        # every step (through a wrapper's __getattr__ a missing attribute costs a raised AttributeError)
        self._reports_fault = hasattr(vehicle, "fault")
        self.base_wrench = base_wrench
        self._t_ns = 0
        self._pose = start
        self._safe_stop = SafeStopHold()
        vehicle.reset(start)

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """A failed step (FMU doStep error: RuntimeError) holds the last state and reports ``fmu_error``
        (the safety supervisor's); ``hold`` (the safe stop) holds station at the pose at the stop."""
        f_b = self.base_wrench()
        if t_ns == 0:  # the start pose (reset), logged so that a replay of the log starts at t = 0
            return {"pose": self.start, "arm_wrench": f_b}
        dt = (t_ns - self._t_ns) / NS_PER_S
        self._t_ns = t_ns
        setpoint = self._safe_stop.vehicle(bool(inputs["hold"]), inputs["setpoint"], self._pose)
        try:
            state = self.vehicle.step(dt, VehicleInputs(setpoint=setpoint, arm_wrench=f_b))
        except RuntimeError as exc:  # a failed step (FMU doStep): the last state is held
            return {"arm_wrench": f_b, "fmu_error": str(exc)}
        self._pose = state.pose
        out: dict[str, Any] = {"pose": state.pose, "arm_wrench": f_b, "stamp": t_ns}
        fault = self.vehicle.fault if self._reports_fault else None  # a link-monitored vehicle's faults
        if fault is not None and fault != self._fault:
            out["fault"] = fault
        self._fault = fault
        return out

    def close(self) -> None:
        """Close the vehicle model if it holds resources (an FMU)."""
        close = getattr(self.vehicle, "close", None)
        if close is not None:
            close()


class PlatformComponent(Component):
    """Motion cueing -> the Stewart platform over CAN, at the vehicle rate (33 Hz).

    The vehicle pose plus the disturbance offset (world axes; ``offset(t_s) -> (3,)``) is cued into the
    platform's workspace (rig.stewart.cueing.MotionCueing, origin = the vehicle's start pose), sent by the
    real driver (CanStewartPlatform, the DBC's frames) over a python-can virtual bus to the simulated
    controller (SimulatedStewartController: leg lag, rate limit, FK), stepped one cycle per tick. Outputs:
    ``target`` = the controller's platform top in the world (stewart_base_in_world @ pose), to the world over
    the CAN-latency connection; ``commanded`` = the cued pose in the world; ``disturbance`` (3); ``clips``
    (the cueing's clip records of this tick, when any).
    """

    def __init__(
        self,
        cueing: MotionCueing,
        driver: CanStewartPlatform,
        controller: SimulatedStewartController | None,
        stewart_base_in_world: Pose,
        offset: Callable[[float], Vec],
        rate_hz: float,
        start: Pose,
        faults: FaultSchedule | None = None,
    ) -> None:
        super().__init__(
            "platform",
            rate_hz=rate_hz,
            inputs={"vehicle_pose": start, "hold": False},
            outputs={
                "target": None,
                "commanded": None,
                "disturbance": np.zeros(3),
                "clips": None,
                "pose_cmd": None,
                "legs": None,
                "legs_cmd": None,
                "stamp": None,
            },
        )
        self.cueing = cueing
        self.driver = driver
        self.controller = controller
        self.base_in_world = stewart_base_in_world
        # its floats, made again if the attribute is given a new pose
        self._base_floats = (stewart_base_in_world, *vec3.pose_floats(stewart_base_in_world))
        self.offset = offset
        self._dt = _dt(rate_hz)
        self.clock = [0.0]  # the driver's clock (its staleness check), set to the sim time each tick
        schedule = faults or FaultSchedule()
        self._stuck = StuckLegs(schedule)
        # (a schedule without stuck_leg faults sets no leg stuck, ever: the controller's default)
        self._any_stuck = any(f.kind == "stuck_leg" for f in schedule.faults)
        self._safe_stop = SafeStopHold()

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The vehicle's pose plus the disturbance offset, cued to the platform's workspace, sent as the
        setpoint (the last one held on a safe stop); outputs the platform's pose, the command, the legs and
        the feedback stamp."""
        # on floats (rig.vec3) from the vehicle pose to the outputs: numpy's 3-vector and 3x3 calls cost more
        # than their arithmetic here (each Pose @ Pose ~14 us); Poses are made only for the outputs
        t_s = t_ns / NS_PER_S
        self.clock[0] = t_s
        vehicle: Pose = inputs["vehicle_pose"]
        offset = np.asarray(self.offset(t_s), float)
        dx, dy, dz = offset.tolist()
        x, y, z = vehicle.position.tolist()
        cue = self.cueing.cue_floats((x + dx, y + dy, z + dz), vec3.mat(vehicle.rotation), t_s)
        held = self._safe_stop.platform(bool(inputs["hold"]), cue)  # safe stop: the last setpoint's cue
        p_cmd, R_cmd = held.pose_floats
        self.driver.set_pose_floats(p_cmd, R_cmd)
        if self.controller is not None:  # the simulated controller (None: a real one, running itself)
            # in lockstep the twin answers within its step: the cycle's one read is the poll below
            self.driver.send_cycle()
            if self._any_stuck:
                self._stuck.apply(t_ns, self.controller)  # fault injection: stuck_leg
            self.controller.step(self._dt)
        else:
            self.driver.tick()
        self.driver.poll()
        status = self.driver.read_status()
        if self.controller is not None:
            top = self.controller.pose_floats()
        else:
            top = None if status.pose is None else vec3.pose_floats(status.pose)
        out: dict[str, Any] = {
            "target": None if top is None else self._in_world(*top),
            "commanded": self._in_world(p_cmd, R_cmd),
            "disturbance": offset,
            "pose_cmd": held.pose,
            "legs_cmd": self.driver.setpoint_leg_lengths,  # the set_pose's inverse kinematics
        }
        if status.leg_lengths is not None:
            out["legs"] = status.leg_lengths
        if math.isfinite(status.feedback_age_s):  # the safety watchdog's platform feedback stream
            out["stamp"] = t_ns - round(status.feedback_age_s * NS_PER_S)
        if cue.clips:
            out["clips"] = cue.clips
        return out

    def _in_world(self, p: vec3.V3, R: vec3.M3) -> Pose:
        """``stewart_base_in_world @ (p, R)`` of a platform pose as floats."""
        if self._base_floats[0] is not self.base_in_world:
            self._base_floats = (self.base_in_world, *vec3.pose_floats(self.base_in_world))
        _, p_base, R_base = self._base_floats
        return vec3.pose(vec3.add(vec3.mv(R_base, p), p_base), vec3.mm(R_base, R))

    def close(self) -> None:
        """Close the driver and the simulated controller."""
        self.driver.close()
        if self.controller is not None:
            self.controller.close()


# --- the task: contact, planner, vehicle path, reference, monitor ------------------------------------------
class ContactComponent(Component):
    """First contact (paper §3.2: |f| > f_th, 2 N) on the compensated wrench f_m, at the arm rate. Output
    ``contact`` (its time, ns) once, at the first tick in contact."""

    def __init__(self, threshold_n: float, rate_hz: float) -> None:
        super().__init__("contact", rate_hz=rate_hz, inputs={"f_m": np.zeros(6)}, outputs={"contact": None})
        self.detector = ContactDetector(threshold=threshold_n)
        self.t_contact_ns: int | None = None

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """Output the time of first contact (|f_m| > f_th) once, on the tick it happens."""
        if self.t_contact_ns is None and self.detector.update(inputs["f_m"]):
            self.t_contact_ns = t_ns
            return {"contact": t_ns}
        return {}


@dataclass(frozen=True)
class Plan:
    """The planner's result: the vehicle displacement from first contact in world axes, and the PSO's
    figures (o_total at the optimum and at the fixed base, eq. (9))."""

    offset_world: Vec
    result: OptimizationResult


class PlannerComponent(Component):
    """Base placement (paper §2.3): triggered by first contact, runs hil.planning.optimize_base (constrained
    PSO, Alg. 1) offloaded: in a worker process beside the control loop (``offload``, "process" by default),
    started at the contact instant, its plan delivered exactly ``latency_ns`` later (the loop waits there if
    the search is not done), the same plan as optimize_base called in the loop (the work carries only the
    picklable configuration: task, dims, radius, seed, PSO parameters, the placement problem, the
    envelope). Output ``plan`` (Plan): the planner's offset is in the nominal arm_base axes (rig.planning's
    convention); it is rotated into world axes here, at delivery, with the arm_base's nominal rotation in
    the world."""

    def __init__(
        self,
        task: str,
        dims: int,
        radius_m: float,
        params: PsoParams,
        seed: int,
        R_world_base: Vec,
        latency_ns: int,
        weights: DirectionalWeights | None = None,
        envelope: DisturbanceEnvelope | None = None,
        offload: str = "process",
    ) -> None:
        super().__init__(
            "planner",
            trigger="contact",
            inputs={"contact": None},
            outputs={"plan": None},
            latency_ns=latency_ns,
            offload=offload,
        )
        self.task, self.dims, self.radius, self.params, self.seed = task, dims, radius_m, params, seed
        self.R_world_base = np.asarray(R_world_base, dtype=float)
        self.problem = build_problem(task, weights=weights) if weights is not None else None
        self.envelope = envelope  # the disturbance the planner tightens its constraints by (None: none)

    def work(self, t_ns: int, inputs: dict[str, Any]) -> Callable[[], OptimizationResult]:
        """The search, as a picklable call of optimize_base on the planner's configuration."""
        config = (self.task, self.dims, self.radius, self.seed, self.params, self.problem, self.envelope)
        return functools.partial(optimize_base, *config)

    def finish(self, t_ns: int, result: OptimizationResult) -> dict[str, Any]:
        """The plan of a finished optimisation: its offset turned into world axes, with the result."""
        return {"plan": Plan(self.R_world_base @ np.asarray(result.best_offset_m), result)}

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The plan computed in the caller (what the scheduler's worker and delivery do, at once)."""
        return self.finish(t_ns, self.work(t_ns, inputs)())


class VehiclePathComponent(Component):
    """The vehicle's set point at the vehicle rate: its start pose until a plan arrives, then the planner's
    QuarticSplinePath from the start to start + offset (paper §3.1-3.2), with the speed and acceleration
    limits given. Outputs ``setpoint`` (world pose) and ``arrived`` (time, ns, once, when the path ends)."""

    def __init__(self, start: Pose, rate_hz: float, speed_limit: float, acceleration_limit: float) -> None:
        super().__init__(
            "path", rate_hz=rate_hz, inputs={"plan": None}, outputs={"setpoint": start, "arrived": None}
        )
        self.start = start
        self.speed_limit, self.acceleration_limit = speed_limit, acceleration_limit
        self.path: QuarticSplinePath | None = None
        self._t0_ns = 0
        self._arrived = False

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The vehicle's setpoint along the quartic path to the plan's offset; ``arrived`` (t_ns) once at
        its end."""
        plan: Plan | None = inputs["plan"]
        if plan is None or self._arrived:
            return {}
        if self.path is None:
            self.path = QuarticSplinePath(
                self.start.position,
                self.start.position + plan.offset_world,
                self.speed_limit,
                self.acceleration_limit,
            )
            self._t0_ns = t_ns
        tau = (t_ns - self._t0_ns) / NS_PER_S
        out: dict[str, Any] = {"setpoint": Pose(self.path.position(tau), self.start.rotation)}
        if tau >= self.path.duration:
            self._arrived = True
            out["arrived"] = t_ns
        return out


class TaskReferenceComponent(Component):
    """The task's contact-pose reference for the arm controller, at the arm rate, in the nominal arm_base.

    ``poses(s) -> Pose`` gives the reference at task progress s in [0, 1] (s = 0: the first contact pose);
    the progress follows the quartic timing law (hil.planning.spline.quartic_progress) over ``duration_s``
    from the instant of the ``start`` input (a time in ns: the vehicle's arrival at the optimum, or first
    contact for a fixed base), or from t = 0 when ``start_at_zero``. Outputs ``reference`` (Pose, while it
    changes) and ``progress`` (s).
    """

    def __init__(
        self, poses: Callable[[float], Pose], duration_s: float, rate_hz: float, start_at_zero: bool = False
    ) -> None:
        super().__init__(
            "task",
            rate_hz=rate_hz,
            inputs={"start": 0 if start_at_zero else None},
            outputs={"reference": poses(0.0), "progress": 0.0},
        )
        self.poses = poses
        self.duration_s = duration_s
        self._done = False
        self.t_start_ns: int | None = 0 if start_at_zero else None

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """The reference and progress at ``t_ns`` along the quartic timing law once the task has started
        (nothing before it starts or after it ends)."""
        start = inputs["start"]
        if start is None or self._done:
            return {}
        self.t_start_ns = start
        tau = (t_ns - start) / NS_PER_S / self.duration_s
        if tau <= 0.0:
            return {}
        if tau >= 1.0:
            self._done = True
            s = 1.0
        else:
            s = quartic_progress(tau)
        return {"reference": self.poses(s), "progress": s}


class _WorldReference:
    """The task reference in the world, ``nominal_base @ task_reference``: its position at once (every tick's
    error), as ``nominal_base.apply`` computes it (Pose composition's own position; the matrix product by
    the ndarray method, @'s numbers with less fixed cost); the Pose when first read (the log reads it, the
    metrics do not), once for all the samples that share it."""

    __slots__ = ("nominal_base", "task_reference", "position", "_pose")

    def __init__(self, nominal_base: Pose, task_reference: Pose) -> None:
        self.nominal_base, self.task_reference = nominal_base, task_reference
        self.position: list[float] = (
            nominal_base.rotation.dot(task_reference.position) + nominal_base.position
        ).tolist()
        self._pose: Pose | None = None

    @property
    def pose(self) -> Pose:
        if self._pose is None:
            self._pose = self.nominal_base @ self.task_reference
        return self._pose


class MonitorSample:
    """One 125 Hz sample of the monitor: the contact point (tcp) and its reference in the world, their
    error (world axes, m), the directional index o (eq. (8)) and sigma_min at the current configuration.

    Made of what the monitor has at the tick (the tcp Pose, the error's floats, the joint angles); the
    reference Pose and the error array are made when first read, and ``o`` and ``sigma_min`` (NaN outside a
    trajectory) are computed from the sample's joint angles when first read (a Jacobian, eq. (8) and an
    SVD: most of the monitor's tick, and only the log reads them at every tick). ``q`` holds those joint
    angles (None where the sample has no index): the run's log computes o from them where it writes the
    file, with the monitor's own ``index`` (hil.system.run)."""

    __slots__ = ("t_ns", "vehicle", "tcp", "_reference", "_error", "_index", "_index_of", "q")

    def __init__(
        self,
        t_ns: int,
        vehicle: Pose,
        tcp: Pose,
        reference: Pose | _WorldReference,
        error: Vec | tuple[float, float, float],
        index: tuple[float, float] | Callable[[], tuple[float, float]] = (math.nan, math.nan),
        q: Vec | None = None,
    ) -> None:
        self.t_ns, self.vehicle, self.tcp, self._reference, self._error = t_ns, vehicle, tcp, reference, error
        self.q = q
        self._index = index if isinstance(index, tuple) else None
        self._index_of = None if isinstance(index, tuple) else index

    @property
    def reference(self) -> Pose:
        """The contact point's reference in the world."""
        reference = self._reference
        return reference.pose if isinstance(reference, _WorldReference) else reference

    @property
    def error(self) -> Vec:
        """tcp - reference position (world axes, m)."""
        if not isinstance(self._error, np.ndarray):
            self._error = np.array(self._error)
        return self._error

    def _values(self) -> tuple[float, float]:
        if self._index is None:
            assert self._index_of is not None
            self._index = self._index_of()
        return self._index

    @property
    def o(self) -> float:
        """The directional index o (eq. (8)) at the sample's configuration, computed when first read."""
        return self._values()[0]

    @property
    def sigma_min(self) -> float:
        """The smallest singular value of the tcp Jacobian at the sample's configuration (when first read)."""
        return self._values()[1]


class MonitorComponent(Component):
    """Observes the run at the arm rate for the log and the metrics (it changes nothing).

    The contact point is the tcp in the world (World.tcp_in_world); its reference is the task reference
    (nominal arm_base) in the world, ``nominal_base_in_world @ reference``: a world-fixed point for the hold
    and valve tasks, moving as the task prescribes. Samples the directional index o_i (paper eq. (8),
    hil.planning.manipulability.directional_index, with the tcp frame as the contact frame) at the task's
    trajectory points, progress k / (n_points - 1), while a trajectory runs: their sum is the executed o_total
    (eq. (9)'s sum, Table 3).
    """

    def __init__(
        self,
        world: World,
        nominal_base_in_world: Pose,
        rate_hz: float,
        weights: DirectionalWeights | None,
        n_points: int = 19,
    ) -> None:
        super().__init__(
            "monitor",
            rate_hz=rate_hz,
            inputs={
                "sync": None,
                "reference": None,
                "progress": 0.0,
                "f_m": np.zeros(6),
                "vehicle_pose": None,
            },
            outputs={"sample": None},
        )
        self.world = world
        self.model = world.arm.model
        self.nominal_base = nominal_base_in_world
        self.weights = weights
        self.n_points = n_points
        self.errors: list[tuple[float, float, float]] = []  # tcp - reference (world axes, m), one a tick
        self.wrenches: list[Vec] = []
        self.in_task: list[bool] = []
        self.o_points: list[float] = []
        self._next_point = 0
        self._task_reference: Pose | None = None
        self._reference: _WorldReference | None = None

    def index(self, q: Vec) -> tuple[float, float]:
        """The directional index o (eq. (8), hil.planning.manipulability.directional_index, the tcp frame as
        the contact frame) and the tcp Jacobian's smallest singular value at the joint angles ``q`` (NaN, NaN
        without weights). Reads only the arm model and the weights, fixed for the run: the log's writer
        process calls its copy of it (hil.system.run)."""
        if self.weights is None:
            return math.nan, math.nan
        J = self.model.jacobian(q, "tcp")
        R = self.model.placement(q, "tcp").rotation
        o = float(directional_index(J, R, self.weights))
        sigma = float(np.linalg.svd(J, compute_uv=False)[-1])
        return o, sigma

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        """Record the tick's tcp, reference, error and (at trajectory points) o_i; outputs the sample."""
        tcp, _ = self.world.tcp_in_world()
        task_reference = inputs["reference"]
        if task_reference is not self._task_reference:  # a new sample (Poses are immutable: kept as is)
            self._task_reference = task_reference
            self._reference = _WorldReference(self.nominal_base, task_reference)
        # the error on floats (numpy's subtraction's numbers, without its per-call cost): one 3-tuple a tick
        x, y, z = tcp.position.tolist()
        rx, ry, rz = self._reference.position
        error = (x - rx, y - ry, z - rz)
        progress = float(inputs["progress"])
        self.errors.append(error)
        self.wrenches.append(inputs["f_m"])  # a new array each controller tick, never written into
        if progress > 0.0:
            self.in_task.append(True)
            if self.weights is not None:
                sample = self._sample_in_trajectory(t_ns, inputs["vehicle_pose"], tcp, error, progress)
                return {"sample": sample}
        else:
            self.in_task.append(False)
        return {"sample": MonitorSample(t_ns, inputs["vehicle_pose"], tcp, self._reference, error)}

    def _sample_in_trajectory(
        self, t_ns: int, vehicle: Pose, tcp: Pose, error: tuple[float, float, float], progress: float
    ) -> MonitorSample:
        """The sample of a tick in the trajectory, with its index; o_i at the trajectory points reached."""
        q = self.world.arm.q.copy()
        index: tuple[float, float] | Callable[[], tuple[float, float]]
        index = functools.partial(self.index, q)  # computed where it is used (the points; the log: from q)
        last = self.n_points - 1
        while self._next_point <= last and progress >= self._next_point / last - 1e-12:
            if not isinstance(index, tuple):
                index = index()
            self.o_points.append(index[0])
            self._next_point += 1
        return MonitorSample(t_ns, vehicle, tcp, self._reference, error, index, q)

    @property
    def o_total(self) -> float | None:
        """Sum of o_i over the trajectory points reached (eq. (9)'s sum; None if no trajectory ran)."""
        return float(index_total(self.o_points)) if self.o_points else None
