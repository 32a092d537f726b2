"""build_system(scenario): the simulated rig, the vehicle, the controllers and the task, wired into one
hil.engine.System (the composition root: this module may import every package; the engine imports none).
The rig's own part (world, F/T twin, camera) is composed here; everything both rigs share is added by
compose_control_and_task, which the hardware composition (hil.system.hardware, rig.kind = "hardware")
calls with the real devices instead.

The wiring (docs/engine.md "Wiring of hil run"), components and the ports that connect them:

    world (1 kHz) --joints--> arm, and orders ft, camera, vehicle, monitor after itself (sync)
    ft (125 Hz) --wrench--> arm                                  raw F/T over RDT on 127.0.0.1 (or direct)
    camera (30 Hz) --measurement, camera latency--> estimator (125 Hz) --base_motion (p_v)--> arm
    task (125 Hz) --reference--> arm, monitor;  --progress--> monitor
    arm (125 Hz) --command, feedback--> world;  --f_m--> contact, monitor
    contact (125 Hz) --contact--> planner (event, offloaded optimise.latency_s) --plan--> path (33 Hz)
    path --setpoint--> vehicle (33 Hz) --pose--> platform (33 Hz) --target, CAN latency--> world
    path --arrived--> task (the valve turn / pendulum push starts when the vehicle has reached the optimum)

Geometry (chosen once, here): the platform's nominal pose is rig.world.NOMINAL_PLATFORM_POSE, the arm is
mounted by rig.world.DEFAULT_ARM_MOUNT, the vehicle frame is the platform frame (the vehicle starts at the
nominal platform pose), and the task (valve centre / pendulum bob) sits at hil.planning.tasks.TASK_POINT in
the nominal arm_base, the point the base-placement problem was built for.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.control.arm_controller import ArmController, ArmControlParams
from hil.control.fdc import FdcParams
from hil.engine import System
from hil.errors import BadInputError
from hil.estimation.kalman import BaseMotionFilter, BaseMotionFilterParams
from hil.estimation.tuning import matched_accel_psd
from hil.frames import Pose, skew
from hil.planning.ik import tcp_target_to_tool0, ur_ik
from hil.planning.manipulability import DirectionalWeights
from hil.planning.placement import DEFAULT_BRANCH, first_contact_configuration
from hil.planning.pso import PsoParams
from hil.planning.robust import DisturbanceEnvelope
from hil.planning.tasks import TASK_POINT, TaskTrajectory, pendulum_task, valve_task
from hil.safety.faults import FaultSchedule
from hil.safety.inject import DroppingCamera, FailingVehicle, ImpairedCanBus, LossyLink
from hil.scenario.models import DisturbanceConfig, Scenario, VehicleConfig
from hil.system.components import (
    ArmControllerComponent,
    CameraComponent,
    ContactComponent,
    EstimatorComponent,
    FtSensorComponent,
    MonitorComponent,
    PlannerComponent,
    PlatformComponent,
    TaskReferenceComponent,
    VehicleComponent,
    VehiclePathComponent,
    WorldComponent,
)
from hil.system.safety import add_safety
from rig.arm.interface import ServoJParams
from rig.arm.model import ArmModel
from rig.arm.sim import SimulatedArm
from rig.camera.frames import CameraRig
from rig.camera.sim import FastCamera, RenderedCamera
from rig.objects import GraspCoupling, Pendulum, PendulumParams, Valve, ValveParams
from rig.stewart.cueing import MotionCueing
from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.geometry import StewartGeometry
from rig.stewart.simulated import SimulatedStewartController
from rig.world import DEFAULT_ARM_MOUNT, NOMINAL_PLATFORM_POSE, FollowedPlatform, World
from vehicle_models.base import VehicleModel

_BUS_IDS = itertools.count()

HIL_PLATFORM_GEOMETRY = StewartGeometry.symmetric(
    base_radius=0.5,
    platform_radius=0.3,
    home_height=0.6,
    leg_min=0.45,
    leg_max=0.95,
    pose_min=np.array([-0.2, -0.2, -0.2, *np.radians([-8.0, -8.0, -10.0])]),
    pose_max=np.array([0.2, 0.2, 0.2, *np.radians([8.0, 8.0, 10.0])]),
)
"""The emulating platform: the default symmetric layout (rig/stewart) twice as large, with a +-0.2 m
translation box, so that it reproduces both the 3-D optimum's offset (up to 0.15 m, the search radius) and
Exp. 1's +-0.18 m heave without clipping (every leg 0.686 m at home, stroke 0.45-0.95 m)."""

VEHICLE_PATH_SPEED = 0.1
VEHICLE_PATH_ACCELERATION = 0.1
"""Limits of the vehicle's quartic path to the optimum (m/s, m/s^2; our choice: a slow approach that the
arm's base-motion embedding follows; the 3-D optimum's 0.15 m take 3 s)."""

SERVO = ServoJParams(time=0.008, lookahead=0.05, gain=1000.0)
"""servoJ's parameters for the runner (ur_rtde's ranges 0.03..0.2 s, 100..2000): rig.arm's defaults, damping
ratio 0.79, lag 0.058 s. With ur_rtde's example values (0.1 s, 300: lag 0.108 s) the reset PI (kp 20 1/s,
Table 1) loses its phase margin; with 0.03 s / 2000 (damping 0.67) the FDC-servo loop rings at ~4.7 Hz with
the base motion embedded in the target (docs/control.md) and trips the tcp-speed limit in chicken-head."""


def base_motion_process_noise(scenario: Scenario, measurement_covariance: np.ndarray | None) -> float:
    """The base-motion filter's linear process noise q (m^2/s^3): the q that minimises the filter's
    steady-state RMS error for the disturbance the scenario declares (a sinusoid per axis; for none or a
    replayed log, the paper's, DisturbanceConfig's defaults) seen through the camera (the diagonal of its
    displacement covariance, position part; without one the filter's default sigma), at the camera's rate
    and latency, predicted to the arm's ticks (hil.estimation.tuning.matched_accel_psd, docs/sensing.md).
    The disturbance is in world axes and the filter's in the nominal platform's, which are the world's
    (NOMINAL_PLATFORM_POSE is level, unrotated). The paper's disturbance gives 2.0e-3 with the runner's
    fast camera; the hand-tuned 0.02 it replaces was 10x too large: in T3 the stabilised contact reference
    jittered 1.67 mm RMS (estimate vs truth), 1.2 mm with the matched q (docs/sensing.md)."""
    disturbance = scenario.disturbance if scenario.disturbance.kind == "sinusoid" else DisturbanceConfig()
    if measurement_covariance is not None:
        sigmas = np.sqrt(np.diag(np.asarray(measurement_covariance, dtype=float))[:3])
    else:
        sigmas = np.full(3, BaseMotionFilterParams.meas_std_linear)
    timing = scenario.timing
    return matched_accel_psd(
        np.abs(np.asarray(disturbance.amplitude_m, dtype=float)),
        disturbance.periods_s,
        sigmas,
        timing.camera_hz,
        timing.camera_latency_s,
        timing.arm_hz,
    )


KF_START_STD = (0.002, 0.05)
"""Prior sigma of the base-motion filter at the start (position m / rad, velocity m/s / rad/s): the start
pose is known; the velocity prior covers the paper disturbance's start speed (0.056 m/s on y). With the
filter's default wide prior (0.05, 0.2) the first frames' noise moves p_v by millimetres."""

PLATFORM_SETTLE_CYCLES = 40
"""CAN cycles (33 Hz, 1.2 s) that bring the platform to its start pose before the run (leg lag 0.05 s)."""

GRASP_PRELOAD_M = 0.0075
"""The arm starts pressed 7.5 mm past the valve's contact reference along the tcp z (into the valve), and the
gripper holds the rim at the reference (the grasp at rest there): a 3 N press along the valve axis through
rig.objects' GraspCoupling default (400 N/m, the gripper's compliance), the first contact (> f_th = 2 N) the
planner waits for; the admittance (f_r = 0 on z) then relieves it and the tcp settles on the reference
(time constant D_a / (K_a + k) = 350 / 650 = 0.54 s). The grasp used to rest 7.5 mm *behind* the reference
(the press at the reference): eq. (4)'s spring K_a then pulled the tcp to a point the object is not at and
held it k / (K_a + k) x 7.5 mm = 4.6 mm off the reference with 1.15 N, towards the folded elbow where the
FDC lags (docs/control.md, T3). The admittance's force loop closes through the grasp stiffness with gain
k / d_p (Table 1's d_p = 350 N s/m): 1.1 1/s at 400 N/m (at 1e4 N/m, 29 1/s, the run diverged)."""

PENDULUM_PUSH_GAINS = {"k_lin": 5000.0, "d_lin": 70.0}
"""The pendulum is pushed through closed fingertips along their approach axis (the contact z): a stiff
contact, not the gripper's 400 N/m compliance. The bob is then held at 0.0506 k / (k + m g / l) = 47.7 mm
for the 8 kg, 0.26 m pendulum (the paper's 0.05 m; 27 mm at 400 N/m). rig.objects' coupling is isotropic,
so the same stiffness acts across the push: with 1e4 N/m the tcp's 1-2 mm oscillation (docs/engine.md)
loaded it to 51 N, over the safety supervisor's 50 N, and stopped the 3-D optimum's run; 5000 N/m peaks at
40 N. Damping ratio d / (2 sqrt(k m)) = 0.18 on the 8 kg bob, as rig.objects' default."""

PENDULUM_PRELOAD_M = 0.0006
"""The fingertips touch the bob with a 3 N press (0.6 mm through the push contact): the first contact
(> f_th = 2 N) on which the planner starts; the push waits for the vehicle at the optimum (fixed base:
starts at this contact), as the valve turn does."""


def task_side_camera_rig(
    arm_mount: Pose = DEFAULT_ARM_MOUNT, nominal: Pose = NOMINAL_PLATFORM_POSE
) -> CameraRig:
    """rig.camera's default camera and tag turned with the arm's mount about the platform's z axis: the
    camera looks the way the arm works and the tag stands just beyond the task (paper §3.1: the tag locates
    the valve). With the default rig the camera looked away from the task (tag at world x = +0.8 m, task at
    -0.645 m), and the tag's tilt noise, which rotates the measured platform about a point near the tag,
    reached the contact point through a 1.45 m lever instead of 0.16 m."""
    default = CameraRig()
    turn = Pose(np.zeros(3), arm_mount.rotation)
    return CameraRig(
        camera_in_platform=turn @ default.camera_in_platform,
        tag_in_world=nominal @ turn @ nominal.inverse() @ default.tag_in_world,
    )


@dataclass
class SystemHandles:
    """The objects behind the components, for the runner, the log and tests. ``world``: the simulated
    World, or on the hardware rig what is measured of the physical one (hil.system.hardware.MeasuredRig)."""

    scenario: Scenario
    world: Any
    model: ArmModel
    controller: ArmController
    vehicle: VehicleModel
    trajectory: TaskTrajectory | None
    nominal_base_in_world: Pose
    q0: np.ndarray
    components: dict[str, Any] = field(default_factory=dict)
    platform_now: Any = None
    """() -> the world -> platform frame now (the log's frame tree)."""

    @property
    def monitor(self) -> MonitorComponent:
        """The run's monitor component (its samples give the run's metrics)."""
        return self.components["monitor"]


def make_vehicle(
    vehicle_cfg: VehicleConfig,
    arm_mount: Pose,
    *,
    seed: int = 0,
    realtime: bool = False,
    start: Pose = NOMINAL_PLATFORM_POSE,
    obstacles: tuple[Any, ...] = (),
) -> VehicleModel:
    """The vehicle model of a scenario's [vehicle] table (the selection point of `hil run --vehicle`).

    ``arm_mount`` is the arm_base in the vehicle frame (paper eq. (14)); ``seed`` seeds the aerial
    emulator; ``realtime`` runs it as a child process over UDP instead of in lockstep; ``obstacles`` are the
    ground base's static walls (vehicle_models.ground.Wall).
    """
    kind = vehicle_cfg.kind
    if kind == "auv":
        from vehicle_models.auv import AuvVehicle

        return AuvVehicle(params=vehicle_cfg.params or "rexrov", arm_mount=arm_mount)
    if kind == "fmu":
        from vehicle_models.loader import load_fmu_vehicle

        path = vehicle_cfg.mapping or vehicle_cfg.fmu
        return load_fmu_vehicle(Path(str(path)), arm_mount=arm_mount)
    if kind == "ground":
        from vehicle_models.ground import OmniGroundVehicle

        return OmniGroundVehicle(obstacles=obstacles, arm_mount=arm_mount)
    if kind == "aerial":
        from vehicle_models.aerial import AerialMavlinkVehicle

        if realtime:
            return AerialMavlinkVehicle.with_emulator_process(start, seed=seed, arm_mount=arm_mount)
        return AerialMavlinkVehicle.lockstep(seed=seed, arm_mount=arm_mount)
    if kind == "replay":
        from vehicle_models.replay import ReplayVehicle

        return ReplayVehicle(str(vehicle_cfg.log), vehicle_cfg.topic)
    raise BadInputError(f"vehicle kind {kind!r} is not known")


def valve_wall(valve_centre: np.ndarray, approach: np.ndarray, standoff: float = 0.1) -> Any:
    """The wall carrying the valve (a static obstacle for the ground base): its face ``standoff`` behind the
    valve centre along the approach direction (world), 2 m long across it, 0.1 m thick."""
    from vehicle_models.ground import Wall

    thickness = 0.1
    centre = valve_centre + (standoff + 0.5 * thickness) * approach
    yaw = math.atan2(approach[1], approach[0]) + 0.5 * math.pi  # the length axis across the approach
    return Wall((float(centre[0]), float(centre[1])), yaw=yaw, length=2.0, thickness=thickness)


class AxisRotation:
    """Rodrigues' rotations about one unit ``axis``: R(angle) = I + sin(angle) K + (1 - cos(angle)) K^2 with
    K = [axis]x, at a task reference's every tick.

    K and K^2 (numpy's product) are made once; each R is computed on the 9 entries' floats with the
    operations numpy's array expression does, in its order ((I + sin K) + (1 - cos) K^2): the same numbers
    as that expression (tested), without its per-call cost (17 -> 3.6 us a rotation)."""

    __slots__ = ("_terms",)

    def __init__(self, axis: np.ndarray) -> None:
        K = skew(np.asarray(axis, dtype=float))
        identity, k, k2 = np.eye(3).ravel().tolist(), K.ravel().tolist(), (K @ K).ravel().tolist()
        self._terms = tuple(zip(identity, k, k2, strict=True))

    def __call__(self, angle: float) -> np.ndarray:
        sin, versine = math.sin(angle), 1.0 - math.cos(angle)
        return np.array([i + sin * k + versine * kk for i, k, kk in self._terms]).reshape(3, 3)


def valve_reference(trajectory: TaskTrajectory, centre: np.ndarray, turn: float) -> Any:
    """The valve's contact reference at progress s: the first contact pose turned by s * turn about the valve
    axis (+x of the nominal arm_base, hil.planning.tasks) through its centre."""
    first = Pose.from_matrix(trajectory.contact_poses[0])
    rotation = AxisRotation(np.array([1.0, 0.0, 0.0]))
    arm = first.position - centre  # the contact point from the centre, turned at each s

    def at(s: float) -> Pose:
        R = rotation(s * turn)
        return Pose(centre + R.dot(arm), R.dot(first.rotation))  # the method: @'s numbers, less fixed cost

    return at


def pendulum_reference(length: float, offset: float, bob: np.ndarray) -> Any:
    """The pendulum's contact reference at progress s: the bob pushed along +x of the nominal arm_base to a
    horizontal displacement s * offset on its arc (the contact z tangent to the arc, hil.planning.tasks)."""
    first = pendulum_task(n_points=2, bob=bob, length=length, displacement=offset).contact_poses[0]
    first_pose = Pose.from_matrix(first)
    pivot = bob + np.array([0.0, 0.0, length])
    rotation = AxisRotation(np.array([0.0, 1.0, 0.0]))
    arm = first_pose.position - pivot  # the contact point from the pivot, turned at each s

    def at(s: float) -> Pose:
        phi = math.asin(s * offset / length)
        R = rotation(-phi)  # turns the bob's (0, 0, -l) towards +x
        return Pose(pivot + R.dot(arm), R.dot(first_pose.rotation))

    return at


def _controller_params(scenario: Scenario, task_kind: str, ft_bias: np.ndarray) -> ArmControlParams:
    c = scenario.control
    fdc = FdcParams(
        kp=c.fdc.kp,
        ko=c.fdc.ko,
        dp=c.fdc.dp,
        do=c.fdc.do,
        b_max=c.fdc.b_max,
        a=c.fdc.a,
        iterations=c.fdc.iterations,
        internal_dt=c.fdc.internal_dt,
        link_mass=c.fdc.link_mass,
        speed_bound_from="set_point",  # a servo lags its set points: bound their rate (docs/control.md)
    )
    return ArmControlParams.for_task(
        "valve" if task_kind == "valve" else task_kind,
        dt=1.0 / scenario.timing.arm_hz,
        pi_kp_position=c.reset.kp,
        pi_ki_position=c.reset.ip,
        pi_kp_orientation=c.reset.ko,
        pi_ki_orientation=c.reset.io,
        reset_ratio=c.reset.dr if c.reset.reset else 0.0,
        reset_band_gamma=c.reset.gamma,
        reset_band_h=c.reset.h,
        adm_mass_position=c.admittance.mp,
        adm_damping_position=c.admittance.dp,
        adm_stiffness_position=c.admittance.kp,
        adm_mass_orientation=c.admittance.mo,
        adm_damping_orientation=c.admittance.do,
        adm_stiffness_orientation=c.admittance.ko,
        reference_wrench=(*c.force_reference_n, 0.0, 0.0, 0.0),
        ft_bias=tuple(float(v) for v in ft_bias),
        nominal_base_rpy=tuple(float(v) for v in DEFAULT_ARM_MOUNT.rpy()),
        embed_base_motion_in_target=True,  # p_v in the FDC's target: §2.2's chicken-head stabilisation
        embed_reference_motion_in_target=True,  # and the task reference trajectory (Fig. 4)
        # led by the loop's ramp lag: servoJ's lookahead + time and the two ticks of dead time (h)
        reference_lead_s=SERVO.lookahead + SERVO.time + c.reset.h,
        admittance_displacement="tracked",  # the PI tracks the admittance's offset (docs/control.md)
        fdc=fdc,
    )


def planner_envelope(scenario: Scenario, offset: Any, R_world_base: np.ndarray) -> DisturbanceEnvelope | None:
    """The disturbance envelope the planner tightens its constraints by (hil.planning.robust), in the
    nominal arm_base axes: the declared sinusoid amplitude (world axes), or a replayed disturbance's largest
    offset per axis over the run (sampled at the vehicle rate); None without a disturbance or with
    optimise.tighten off. The world box becomes the box |R^T| A in the arm_base axes (exact for the nominal
    base, whose axes are the world's up to sign)."""
    disturbance = scenario.disturbance
    if not scenario.optimise.tighten or disturbance.kind == "none":
        return None
    if disturbance.kind == "sinusoid":
        amplitude = np.abs(np.asarray(disturbance.amplitude_m, dtype=float))
    else:
        t = np.arange(0.0, scenario.duration_s, 1.0 / scenario.timing.vehicle_hz)
        amplitude = np.max(np.abs([offset(float(ti)) for ti in t]), axis=0)
    return DisturbanceEnvelope(np.abs(np.asarray(R_world_base, dtype=float)).T @ amplitude)


def build_system(
    scenario: Scenario, *, realtime: bool = False, hardware: Any = None
) -> tuple[System, SystemHandles]:
    """The engine System of a scenario, and the handles behind its components: on the simulated rig, or
    (rig.kind = "hardware") on the devices of [rig.hardware] (hil.system.hardware; ``hardware``: its
    HardwareOptions). ``realtime``: the run will be paced by the wall clock (the aerial emulator then runs
    as a process)."""
    if scenario.rig.kind == "hardware":
        from hil.system.hardware import build_hardware_system

        return build_hardware_system(scenario, hardware)
    with ExitStack() as on_failure:  # what a build that fails opened is closed again; a run closes the rest
        built = _build_simulated(scenario, realtime, on_failure)
        on_failure.pop_all()
    return built


def _build_simulated(
    scenario: Scenario, realtime: bool, on_failure: ExitStack
) -> tuple[System, SystemHandles]:
    """`build_system` on the simulated rig; every resource opened is registered in ``on_failure``."""
    timing = scenario.timing
    task_cfg = scenario.task
    kind = task_cfg.kind
    model = ArmModel.ur3()

    # the task geometry in the nominal arm_base (hil.planning.tasks) and the first-contact configuration
    trajectory = task_trajectory(task_cfg)
    first_contact = Pose.from_matrix(trajectory.contact_poses[0])
    nominal_base = NOMINAL_PLATFORM_POSE @ DEFAULT_ARM_MOUNT
    contact_in_world = nominal_base @ first_contact

    # the platform loop: cueing -> CAN driver -> in-process CAN bus -> simulated controller. Before the run
    # the platform is driven to its start pose (the vehicle's start pose plus the disturbance at t = 0: the
    # paper's phases start x at +A), as the rig's platform is before a run.
    offset = disturbance_offset(scenario)
    cueing = MotionCueing(HIL_PLATFORM_GEOMETRY, origin=NOMINAL_PLATFORM_POSE)
    bus_name = f"hil-system-{next(_BUS_IDS)}"
    driver_bus, controller_bus = open_bus("inprocess", bus_name), open_bus("inprocess", bus_name)
    platform_clock = [0.0]  # the platform component's sim time, the driver's clock
    faults = FaultSchedule(scenario.faults, scenario.seed)  # fault injection (hil.safety), none by default
    can_faults = any(f.kind in ("can_loss", "can_delay") for f in faults.faults)  # else no wrapper to pass
    host_bus = (
        ImpairedCanBus(driver_bus, faults, clock=lambda: round(platform_clock[0] * 1e9))
        if can_faults
        else driver_bus
    )
    on_failure.callback(controller_bus.shutdown)
    on_failure.callback(host_bus.shutdown)  # (wrapped: and the driver's bus it wraps)
    driver = CanStewartPlatform(host_bus, HIL_PLATFORM_GEOMETRY, clock=lambda: platform_clock[0])
    stewart = SimulatedStewartController(controller_bus, HIL_PLATFORM_GEOMETRY)
    stewart_base_in_world = NOMINAL_PLATFORM_POSE @ HIL_PLATFORM_GEOMETRY.home_pose().inverse()
    p0 = np.asarray(offset(0.0), dtype=float)
    start_cue = cueing.cue(Pose(NOMINAL_PLATFORM_POSE.position + p0, NOMINAL_PLATFORM_POSE.rotation))
    driver.enable()
    for _ in range(PLATFORM_SETTLE_CYCLES):
        driver.set_pose(start_cue.pose)
        driver.tick()
        stewart.step(1.0 / timing.vehicle_hz)
        driver.poll()
    cueing.clips.clear()
    platform_start = stewart_base_in_world @ stewart.pose

    q0 = start_configuration(model, trajectory, start_tcp_in_world(kind, contact_in_world), platform_start)

    # the world: the arm at first contact on the followed platform, the object grasped
    camera_rig = task_side_camera_rig()
    world = World(
        arm=SimulatedArm(q0=q0, servo=SERVO), platform=FollowedPlatform(platform_start), camera_rig=camera_rig
    )
    tcp, _ = world.tcp_in_world()
    if kind == "valve":
        R_wb = nominal_base.rotation
        # valve frame: z along the valve axis (+x of the arm base), x radial at angle 0 (up): the wheel
        # turns about its +z, the sense of the reference's turn
        R_valve = R_wb @ np.column_stack([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
        valve = Valve(
            Pose(nominal_base.apply(TASK_POINT), R_valve),
            ValveParams(diameter=task_cfg.diameter_m, grasp_radius=0.5 * task_cfg.diameter_m),
        )
        # the gripper holds the rim at the contact reference (the grasp at rest there); the tcp starts pressed
        grasp = GraspCoupling.attach(contact_in_world, valve.grasp_pose())  # rig.objects' gripper compliance
        world = World(arm=world.arm, platform=world.platform, obj=valve, grasp=grasp, camera_rig=camera_rig)
    elif kind == "pendulum":
        params = PendulumParams(mass=task_cfg.mass_kg, length=task_cfg.length_m)
        pivot = Pose(tcp.position + np.array([0.0, 0.0, task_cfg.length_m]), nominal_base.rotation)
        pendulum = Pendulum(pivot, params)
        rest_tcp = Pose(tcp.position - PENDULUM_PRELOAD_M * tcp.rotation[:, 2], tcp.rotation)
        grasp = GraspCoupling.attach(rest_tcp, pendulum.grasp_pose(), **PENDULUM_PUSH_GAINS)
        world = World(
            arm=world.arm, platform=world.platform, obj=pendulum, grasp=grasp, camera_rig=camera_rig
        )

    system = System()
    on_failure.callback(close_components, system)
    comps: dict[str, Any] = {}

    def add(component: Any) -> Any:
        comps[component.name] = system.add(component)
        return component

    add(WorldComponent(world, timing.world_hz, platform_period_s=1.0 / timing.vehicle_hz))
    ft = add(FtSensorComponent(world, timing.arm_hz, scenario.rig.ft_transport, scenario.seed + 1, faults))
    camera_cls = RenderedCamera if scenario.rig.camera == "rendered" else FastCamera
    camera = camera_cls(
        world.platform_pose,
        world.camera_rig,
        rate_hz=timing.camera_hz,
        latency_s=timing.camera_latency_s,
        seed=scenario.seed,
    )
    add(CameraComponent(DroppingCamera(camera, faults)))
    c = system.connect
    for sink in ("ft.sync", "camera.sync"):  # the sensors read the world after its step
        c("world.joints", sink)
    camera_latency = timing.camera_latency_ns
    rig = RigInterfaces(
        world=world,
        joints="world.joints",
        arm_command="world.command",
        arm_command_feedback=True,
        arm_stop="world.stop_arm",
        ft_bias=ft.bias,
        base_wrench=world.arm.base_wrench,
        camera_covariance=camera.measurement_covariance() if isinstance(camera, FastCamera) else None,
        camera_delay_ns=camera_latency,
        driver=driver,
        stewart=stewart,
        platform_start=platform_start,
        platform_clock=platform_clock,
        platform_now=lambda: world._platform.pose,
    )
    handles = compose_control_and_task(
        system, comps, scenario, rig, model, trajectory, q0, cueing, offset, faults, realtime
    )
    can_latency = timing.can_latency_ns
    c("platform.target", "world.platform", delay_ns=can_latency, feedback=can_latency == 0)
    return system, handles


def compose_control_and_task(
    system: System,
    comps: dict[str, Any],
    scenario: Scenario,
    rig: RigInterfaces,
    model: ArmModel,
    trajectory: TaskTrajectory,
    q0: np.ndarray,
    cueing: MotionCueing,
    offset: Any,
    faults: FaultSchedule,
    realtime: bool,
) -> SystemHandles:
    """The components both rigs share, added to ``system`` after the rig's own (world or devices, F/T,
    camera): the base-motion estimator, the arm controller, the vehicle, the platform loop, contact,
    planner, vehicle path, task reference, monitor and the safety supervisor, and their connections."""
    timing = scenario.timing
    task_cfg = scenario.task
    kind = task_cfg.kind
    first_contact = Pose.from_matrix(trajectory.contact_poses[0])
    nominal_base = NOMINAL_PLATFORM_POSE @ DEFAULT_ARM_MOUNT
    world = rig.world
    stewart_base_in_world = NOMINAL_PLATFORM_POSE @ HIL_PLATFORM_GEOMETRY.home_pose().inverse()
    start_displacement = NOMINAL_PLATFORM_POSE.inverse() @ rig.platform_start
    start_p_v = np.concatenate([start_displacement.position, start_displacement.rpy()])

    def add(component: Any) -> Any:
        comps[component.name] = system.add(component)
        return component

    # the start displacement is known (the platform was driven there before the run): a tight prior
    kf_params = BaseMotionFilterParams(
        accel_psd_linear=base_motion_process_noise(scenario, rig.camera_covariance),
        initial_std_position=KF_START_STD[0],
        initial_std_velocity=KF_START_STD[1],
        measurement_covariance=rig.camera_covariance,
    )
    add(EstimatorComponent(BaseMotionFilter(kf_params), timing.arm_hz, DEFAULT_ARM_MOUNT, start_p_v))

    controller = ArmController(model, _controller_params(scenario, kind, rig.ft_bias))
    controller.reset(q0, first_contact)
    add(ArmControllerComponent(controller, timing.arm_hz))

    obstacles = ()
    if scenario.vehicle.kind == "ground":
        approach = nominal_base.rotation @ np.array([1.0, 0.0, 0.0])
        obstacles = (valve_wall(nominal_base.apply(TASK_POINT), approach),)
    vehicle = make_vehicle(
        scenario.vehicle,
        DEFAULT_ARM_MOUNT,
        seed=scenario.seed,
        realtime=realtime,
        start=NOMINAL_PLATFORM_POSE,
        obstacles=obstacles,
    )
    vehicle = FailingVehicle(vehicle, faults)  # fault injection: fmu_error
    if scenario.vehicle.kind == "aerial":  # fault injection: mavlink_loss on the vehicle's MAVLink link
        vehicle.vehicle.link = LossyLink(vehicle.vehicle.link, faults, clock=lambda: vehicle.t_ns)
    add(VehicleComponent(vehicle, NOMINAL_PLATFORM_POSE, rig.base_wrench))
    platform = add(
        PlatformComponent(
            cueing,
            rig.driver,
            rig.stewart,
            stewart_base_in_world,
            offset,
            timing.vehicle_hz,
            NOMINAL_PLATFORM_POSE,
            faults,
        )
    )
    platform.clock = rig.platform_clock  # the component sets it each tick

    add(ContactComponent(task_cfg.contact_threshold_n, timing.arm_hz))
    opt = scenario.optimise
    planned = opt.dims != 0 and kind in ("valve", "pendulum")
    if planned:
        pso = PsoParams(n_pop=opt.n_pop, l_max=opt.l_max, omega=opt.omega, eps1=opt.eps1, eps2=opt.eps2)
        add(
            PlannerComponent(
                kind,
                opt.dims,
                opt.radius_m,
                pso,
                scenario.seed,
                nominal_base.rotation,
                round(opt.latency_s * 1e9),
                DirectionalWeights(f_w=opt.fw, v_w=opt.vw),
                planner_envelope(scenario, offset, nominal_base.rotation),
            )
        )
    add(
        VehiclePathComponent(
            NOMINAL_PLATFORM_POSE, timing.vehicle_hz, VEHICLE_PATH_SPEED, VEHICLE_PATH_ACCELERATION
        )
    )
    if kind == "valve":
        poses = valve_reference(trajectory, TASK_POINT, task_cfg.angle_rad)
        add(TaskReferenceComponent(poses, task_cfg.turn_time_s, timing.arm_hz))
    elif kind == "pendulum":
        poses = pendulum_reference(task_cfg.length_m, task_cfg.offset_m, TASK_POINT)
        add(TaskReferenceComponent(poses, task_cfg.move_s, timing.arm_hz))
    else:
        add(TaskReferenceComponent(lambda s: first_contact, 1.0, timing.arm_hz))
    weights = trajectory.weights if kind in ("valve", "pendulum") else None
    add(MonitorComponent(world, nominal_base, timing.arm_hz, weights, trajectory.n_points))

    # --- connections -------------------------------------------------------------------------------------
    c = system.connect
    for sink in ("vehicle.sync", "monitor.sync", "arm.joints"):
        c(rig.joints, sink)
    c("ft.wrench", "arm.wrench")
    camera_delay = rig.camera_delay_ns
    c("camera.measurement", "estimator.measurement", delay_ns=camera_delay, feedback=camera_delay == 0)
    c("estimator.base_motion", "arm.base_motion")
    c("task.reference", "arm.reference")
    c("task.reference", "monitor.reference")
    c("task.progress", "monitor.progress")
    c("arm.command", rig.arm_command, feedback=rig.arm_command_feedback)
    c("arm.f_m", "contact.f_m")
    c("arm.f_m", "monitor.f_m")
    if planned:
        c("contact.contact", "planner.contact")
        c("planner.plan", "path.plan", feedback=True)  # delivered latency_ns after contact anyway
    c("path.setpoint", "vehicle.setpoint")
    c("vehicle.pose", "platform.vehicle_pose")
    c("vehicle.pose", "monitor.vehicle_pose")
    if kind in ("valve", "pendulum"):  # the task starts with the vehicle at the optimum (fixed: at contact)
        c("path.arrived" if planned else "contact.contact", "task.start", feedback=True)
    comps["safety"] = add_safety(
        system,
        scenario,
        world,
        model,
        HIL_PLATFORM_GEOMETRY,
        NOMINAL_PLATFORM_POSE,
        joints_source=rig.joints,
        arm_stop=rig.arm_stop,
        camera_delay_ns=rig.camera_delay_ns,
    )

    return SystemHandles(
        scenario=scenario,
        world=world,
        model=model,
        controller=controller,
        vehicle=vehicle,
        trajectory=trajectory if kind != "hold" else None,
        nominal_base_in_world=nominal_base,
        q0=q0,
        components=comps,
        platform_now=rig.platform_now,
    )


def task_trajectory(task_cfg: Any) -> TaskTrajectory:
    """The task's geometry in the nominal arm_base (hil.planning.tasks); the hold task uses the valve's
    first contact."""
    kind = task_cfg.kind
    if kind == "pendulum":
        return pendulum_task(length=task_cfg.length_m, displacement=task_cfg.offset_m)
    return valve_task(
        diameter=task_cfg.diameter_m if kind == "valve" else 0.1,
        turn=task_cfg.angle_rad if kind == "valve" else math.pi / 2,
    )


def disturbance_offset(scenario: Scenario) -> Any:
    """The disturbance as a function offset(t_s) -> (3,) world position offset."""
    disturbance = scenario.disturbance
    if disturbance.kind == "replay":
        from vehicle_models.replay import ReplayDisturbance

        return ReplayDisturbance(str(disturbance.log), disturbance.topic).offset
    return disturbance.offset


def start_tcp_in_world(task_kind: str, contact_in_world: Pose) -> Pose:
    """Where the tcp starts (world): at the first contact, and for the valve pressed GRASP_PRELOAD_M past
    the rim along the approach (the first contact's force; the grasp rests at the contact itself)."""
    if task_kind != "valve":
        return contact_in_world
    pressed = contact_in_world.position + GRASP_PRELOAD_M * contact_in_world.rotation[:, 2]
    return Pose(pressed, contact_in_world.rotation)


def start_configuration(
    model: ArmModel, trajectory: TaskTrajectory, start_tcp: Pose, platform_start: Pose
) -> np.ndarray:
    """The arm with its tcp at ``start_tcp`` (world; the first contact), seen from its actual (start)
    base: IK in the kept branch."""
    tool = model.tool
    assert tool is not None
    base_start = platform_start @ DEFAULT_ARM_MOUNT
    target = tcp_target_to_tool0((base_start.inverse() @ start_tcp).matrix(), tool.tcp)
    q_nominal = first_contact_configuration(trajectory, tool.tcp, model.q_min, model.q_max)
    ik = ur_ik(target, DEFAULT_BRANCH, model.q_min, model.q_max, q_ref=q_nominal)
    if not bool(ik.feasible):
        raise BadInputError("the first contact is not reachable from the platform's start pose")
    return np.asarray(ik.q, dtype=float)


@dataclass
class RigInterfaces:
    """What a rig composition (the simulated rig here, the real one in hil.system.hardware) hands the
    composition of everything else, which is the same on both rigs (ros2_control: the same controllers
    behind either implementation of the hardware interfaces)."""

    world: Any
    """World, or hil.system.hardware.MeasuredRig: tcp_in_world(), arm (q, qd, tau, model), t."""
    joints: str
    """The output carrying the measured (q, qd) at the arm rate."""
    arm_command: str
    """The input the arm command goes to, and whether that connection is a feedback one."""
    arm_command_feedback: bool
    arm_stop: str
    """The input taking the safety supervisor's stop_arm flag."""
    ft_bias: np.ndarray
    base_wrench: Any
    """f_b (paper eq. (14)) now: () -> (6,)."""
    camera_covariance: np.ndarray | None
    camera_delay_ns: int
    """The delay of the camera -> estimator connection (simulated: the camera latency)."""
    driver: CanStewartPlatform
    stewart: SimulatedStewartController | None
    """The simulated platform controller; None on the real rig (the controller runs itself)."""
    platform_start: Pose
    platform_clock: list[float]
    platform_now: Any
    """() -> world -> platform frame now (the log's frame tree)."""


def close_components(system: System) -> None:
    """Close every component of ``system`` (a build that failed half way: no run will close them)."""
    for component in reversed(list(system.components.values())):
        with contextlib.suppress(Exception):
            component.close()
