"""run_scenario: build a scenario's system, run it, log it, and compute its metrics."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from hil.engine import AsFastAsPossible, RealTime, Scheduler
from hil.engine.blas import use_blas_threads
from hil.engine.progress import progress_bar
from hil.frames import Pose
from hil.log import Recorder, RunLog, write_run_header, write_run_result
from hil.log.channels import ARM_LINKS
from hil.log.schemas import Transform, transform_numbers
from hil.safety.supervisor import STOP_ACTION
from hil.scenario.models import Scenario
from hil.system import metrics
from hil.system.build import SystemHandles, build_system
from hil.system.components import MonitorSample, Plan
from hil.system.hardware import HardwareOptions
from rig.arm.model import ArmModel

JOINT_NAMES = [f"joint_{i}" for i in range(1, 7)]
WRENCH_WINDOW_NOTE = "max_force_n / max_torque_nm are taken while the task trajectory runs (and after it)"


@dataclass
class RunResult:
    """The outcome of one scenario run; ``to_dict`` is the object `hil run --json` prints."""

    scenario: str
    sim_time_s: float
    wall_time_s: float
    rtf: float
    metrics: dict[str, Any]
    log: str | None
    engine: dict[str, Any] = field(default_factory=dict)
    rig: str = "sim"
    """The scenario's rig.kind ("hardware": paced by the wall clock, whatever was asked)."""
    log_close_s: float | None = None
    """Wall time of the log's finalisation after the run (the writer process's backlog, the file's summary):
    the run's command takes about wall_time_s + log_close_s (None without a log; null in the log's own result
    record, which is written before the close)."""

    def to_dict(self) -> dict[str, Any]:
        """The result as the JSON line of ``hil run --json``."""
        return {
            "scenario": self.scenario,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "rtf": self.rtf,
            "metrics": self.metrics,
            "log": self.log,
            "log_close_s": self.log_close_s,
        }


def _json_number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class _Events:
    """The run's events (contact, optimiser result, arrival, faults, clips): kept for the result, and
    written to /events when there is a log."""

    def __init__(self) -> None:
        self.items: list[dict[str, Any]] = []
        self.safety_stop: str | None = None

    def add(self, log: RunLog | None, t_ns: int, text: str, level: str = "info", **fields: Any) -> None:
        """An event; ``fields`` are structured values beside the text (in the result only: the log's
        /events is foxglove.Log, text)."""
        self.items.append({"t_s": t_ns / 1e9, "level": level, "text": text, **fields})
        if log is not None:
            log.event(t_ns, text, level)


def _link_edges(
    model: ArmModel, q: np.ndarray, link_frames: list[tuple[str, int]]
) -> list[tuple[str, str, Transform]]:
    """The arm's links and tool0 in the frame tree (hil.log.FRAME_PARENT) at the joint angles q.

    link_frames: (name, Pinocchio frame id) of the arm's links and tool0, in chain order. One kinematics
    pass for all of them; each link in its parent link is Pinocchio's SE3.actInv, handed to the log as the
    rows of its homogeneous matrix (plain floats: no Pose and no arrays per edge).
    """
    pm, data = model.pin_model, model.data
    pin.framesForwardKinematics(pm, data, q)
    edges: list[tuple[str, str, Transform]] = []
    oMf = data.oMf  # placements in arm_base, the model's root
    parent_name, parent = "arm_base", None
    for link, frame_id in link_frames:
        M = oMf[frame_id]
        edges.append((parent_name, link, (M if parent is None else parent.actInv(M)).homogeneous.tolist()))
        parent_name, parent = link, M
    return edges


_IDENTITY = Pose()
N_JOINTS = len(JOINT_NAMES)


def _rows(numbers: Sequence[float]) -> Transform:
    """A transform's 12 numbers (hil.log.schemas.TransformNumbers) as its rows: the same numbers."""
    return (numbers[0:4], numbers[4:8], numbers[8:12])


def _frame_tree(handles: SystemHandles) -> Callable[..., list[tuple[str, str, Transform]]]:
    """The /tf message's function (hil.log.RunLog.derive): the frame tree at one arm tick from the tick's
    joint angles and the moving frames' transforms (``_tree_arguments``), the arm's links by kinematics
    (``_link_edges``).

    It runs where the log is written (the writer process, a fork made when the log opens): it closes over
    what is fixed for the run (the arm model, the mount, the tool, the camera) and takes what moves."""
    world, model = handles.world, handles.model
    pm = model.pin_model
    link_frames = [(link, pm.getFrameId(link)) for link in (*ARM_LINKS, "tool0")]
    arm_mount, tool, camera = world.arm_mount, model.tool, world.camera_rig.camera_in_platform
    has_object = world.obj is not None

    def frame_tree(*numbers: float) -> list[tuple[str, str, Transform]]:
        q = np.array(numbers[:N_JOINTS])
        moving = numbers[N_JOINTS:]
        edges: list[tuple[str, str, Transform]] = [
            ("world", "vehicle", _rows(moving[0:12])),
            ("vehicle", "platform", _rows(moving[12:24])),
            ("platform", "arm_base", arm_mount),
        ]
        edges += _link_edges(model, q, link_frames)
        if tool is not None:
            edges.append(("tool0", "ft_sensor", tool.ft_sensor))
            edges.append(("tool0", "tcp", tool.tcp))
        edges.append(("tcp", "contact", _IDENTITY))
        edges.append(("platform", "camera", camera))
        if has_object:
            edges.append(("world", "valve", _rows(moving[24:36])))
        return edges

    return frame_tree


def _tree_arguments(handles: SystemHandles, sample: MonitorSample, q: np.ndarray) -> list[float]:
    """``_frame_tree``'s arguments at one arm tick: the joint angles, then the 12 numbers of the vehicle in
    the world, of the platform in the vehicle and (with a task object) of the object's frame in the world."""
    vehicle = sample.vehicle
    numbers = [
        *q.tolist(),
        *transform_numbers(vehicle),
        *transform_numbers(vehicle.inverse() @ handles.platform_now()),
    ]
    obj = handles.world.obj
    if obj is not None:
        numbers += transform_numbers(obj.hinge_pose())
    return numbers


def _planner_index(handles: SystemHandles) -> Callable[..., dict[str, float] | None]:
    """The /planner/index message's function (hil.log.RunLog.derive): o and sigma_min (eq. (8), the
    monitor's own ``MonitorComponent.index``) at a sample's joint angles, with the run's o_total so far;
    no message where o is not finite. It runs where the log is written (the writer process, a fork: the
    monitor's arm model and weights, fixed for the run, as they were when the log opened)."""
    monitor = handles.monitor

    def planner_index(o_total: float, *q: float) -> dict[str, float] | None:
        o, sigma_min = monitor.index(np.array(q))
        if not math.isfinite(o):
            return None
        return {"o": o, "o_total": o_total, "sigma_min": sigma_min}

    return planner_index


def _derive_messages(log: RunLog, handles: SystemHandles) -> None:
    """The log's derived channels (computed where the file is written, from the few numbers shipped):
    registered before the log opens."""
    log.derive("/tf", _frame_tree(handles))
    log.derive("/planner/index", _planner_index(handles))


def _make_recorder(log: RunLog, handles: SystemHandles, events: _Events) -> Recorder:
    rec = Recorder(log)
    world = handles.world

    def monitor(lg: RunLog, t: int, s: MonitorSample) -> None:
        q, qd = world.arm.q, world.arm.qd
        lg.derived("/tf", t, *_tree_arguments(handles, s, q))
        lg.pose("/tcp/pose", t, "world", s.tcp)
        lg.pose("/tcp/reference", t, "world", s.reference)
        e = s.error
        lg.scalars("/control/error", t, {"x": e[0], "y": e[1], "z": e[2], "norm": float(np.linalg.norm(e))})
        tau = world.arm.tau
        lg.joints("/arm/joints", t, JOINT_NAMES, q, qd, () if tau is None else tau)
        if s.q is not None:  # a sample with an index: written where o is finite (planner_index decides)
            lg.derived("/planner/index", t, handles.monitor.o_total or 0.0, *s.q.tolist())

    rec.route("monitor", "sample", monitor)

    def ft_wrench(lg: RunLog, t: int, w: np.ndarray) -> None:
        # a non-finite reading (a faulty sensor) has no hil.Wrench form: the safety event on /events says it
        if np.all(np.isfinite(w)):
            lg.wrench("/ft/wrench", t, "ft_sensor", w)

    rec.route("ft", "wrench", ft_wrench)
    rec.route("arm", "f_m", lambda lg, t, w: lg.wrench("/contact/wrench", t, "contact", w))
    rec.route(
        "arm",
        "integral",
        lambda lg, t, x: lg.scalars("/control/integral", t, dict(zip("xyz", x, strict=True))),
    )
    rec.route("arm", "command", lambda lg, t, c: lg.joints("/arm/command", t, JOINT_NAMES, c.q, c.qd, []))
    rec.route("estimator", "tag", lambda lg, t, m: lg.pose("/tag/pose", t, "camera", m.tag_in_camera))
    rec.route(
        "estimator",
        "base_motion",
        lambda lg, t, p: lg.scalars(
            "/base_motion", t, dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), p, strict=True))
        ),
    )
    rec.route("vehicle", "pose", lambda lg, t, p: lg.pose("/vehicle/pose", t, "world", p))
    rec.route("vehicle", "arm_wrench", lambda lg, t, w: lg.wrench("/vehicle/arm_wrench", t, "arm_base", w))
    rec.route("platform", "commanded", lambda lg, t, p: lg.pose("/platform/pose", t, "world", p))
    rec.route(
        "platform",
        "disturbance",
        lambda lg, t, d: lg.scalars("/disturbance", t, dict(zip("xyz", d, strict=True))),
    )
    return rec


class _EventObserver:
    """The scheduler observer that turns outputs into the run's events; it observes only the components
    it reads (``components``: the scheduler calls it for those alone)."""

    components = frozenset({"contact", "planner", "path", "safety", "vehicle", "arm", "platform"})

    def __init__(self, events: _Events, log: RunLog | None) -> None:
        self.events = events
        self.log = log
        self.clipping: tuple[str, ...] = ()  # the platform's clipped cueing axes at its last cycle

    def __call__(self, t: int, component: str, outputs: dict[str, Any]) -> None:
        events, log = self.events, self.log
        if component == "contact" and "contact" in outputs:
            events.add(log, t, "first contact (|f_m| > f_th)")
        elif component == "planner" and "plan" in outputs:
            plan: Plan = outputs["plan"]
            r = plan.result
            events.add(
                log,
                t,
                f"optimiser: offset {np.round(plan.offset_world, 4).tolist()} m (world), o_total "
                f"{r.o_total:.2f} vs {r.o_total_fixed:.2f} fixed ({r.evaluations} evaluations)",
                offset_world_m=[float(v) for v in plan.offset_world],
                o_total_planned=float(r.o_total),
                o_total_fixed=float(r.o_total_fixed),
            )
        elif component == "path" and "arrived" in outputs:
            events.add(log, t, "vehicle at the optimum")
        elif component == "safety" and "events" in outputs:
            for e in outputs["events"]:
                events.add(log, t, e.text(), "error" if e.action == STOP_ACTION else "warning")
        elif component == "vehicle" and outputs.get("fault"):
            events.add(log, t, f"vehicle fault: {outputs['fault']}", "error")
            events.safety_stop = events.safety_stop or f"vehicle fault: {outputs['fault']}"
        elif component == "arm" and outputs.get("fault"):
            events.add(log, t, f"arm controller fault: {outputs['fault']}", "warning")
        elif component == "platform":
            # one event when the clipped axes change, not one per 33 Hz cycle while they stay clipped
            axes = tuple(c.axis for c in outputs.get("clips") or ())
            if axes != self.clipping:
                text = "platform cueing clips " + ", ".join(axes) if axes else "platform cueing within limits"
                events.add(log, t, text, "warning" if axes else "info")
                self.clipping = axes


def _metrics(
    handles: SystemHandles, deadline_misses: int, safety_stop: str | None, events: _Events
) -> dict[str, Any]:
    mon = handles.monitor
    errors = np.array(mon.errors) if mon.errors else np.zeros((0, 3))
    wrenches = np.array(mon.wrenches) if mon.wrenches else np.zeros((0, 6))
    in_task = np.array(mon.in_task, dtype=bool)
    if handles.trajectory is not None and in_task.any():
        wrenches = wrenches[np.argmax(in_task) :]
    safety = handles.components["safety"].supervisor.summary()  # hil.safety: the supervisor's verdict
    return {
        "position_error_norm": metrics.position_error_norm(errors),
        "max_abs_position_error_m": metrics.max_abs_position_error(errors),
        "max_force_n": metrics.max_force(wrenches),
        "max_torque_nm": metrics.max_torque(wrenches),
        "o_total": _json_number(metrics.o_total(mon.o_points)),
        "o_points": len(mon.o_points),
        "deadline_misses": int(deadline_misses),
        "safety_stop": safety_stop or safety["safety_stop"],
        "safety_stop_t_s": safety["safety_stop_t_s"],
        "safety_events": safety["events"],
        "events": events.items,
    }


def run_scenario(
    scenario: Scenario,
    *,
    log_path: Path | None = None,
    realtime: bool = False,
    live: bool = False,
    progress: bool = False,
    hardware: HardwareOptions | None = None,
    workers: bool = True,
) -> RunResult:
    """Run ``scenario`` on its rig; write the MCAP log to ``log_path`` (None: no file, unless ``live``),
    paced by the wall clock with ``realtime`` (at timing.rtf), served over Foxglove WebSocket with ``live``,
    with a progress bar on stderr for runs over 1 s with ``progress``.

    rig.kind = "hardware" (hil.system.hardware; ``hardware``: its options): the devices of [rig.hardware]
    are connected first (an unreachable one is a BadInputError naming it, and nothing runs), and the run is
    always paced by the wall clock (real time is forced: the physical world runs in real time); the
    result's events and the log's /events say so.

    The planner's search runs in a worker process beside the loop (docs/engine.md "Offloaded
    components"); ``workers=False`` runs it inline in the loop instead (``Scheduler(workers=False)``: the
    synchronous reference, the same result and log to the bit).

    The log is finalised on every exit path (normal end, Ctrl-C, exception). A diverged simulation is a
    safety stop (metrics.safety_stop) and ends the run; an interrupted run reports the sim time reached.

    The process's OpenBLAS pools are set to one thread and left so (hil.engine.blas.use_blas_threads:
    ``use_blas_threads(n)`` sets them back).
    """
    on_hardware = scenario.rig.kind == "hardware"
    paced = realtime or scenario.realtime or on_hardware
    # one BLAS thread for the build and the loop (and the planner's forked worker), left so for the rest
    # of the process: their matrices are 3x3 to 12x12, where OpenBLAS's pools only hand each call over,
    # and restoring a pool after the fork restarts it (~0.1 s of spinning a run; hil.engine.blas)
    use_blas_threads(1)
    # built before the progress bar shows: a device that cannot be reached is the only line printed
    system, handles = build_system(scenario, realtime=paced, hardware=hardware)
    with progress_bar(scenario.duration_ns, enabled=progress) as bar:
        return _run_scenario(scenario, system, handles, log_path, paced, live, bar, workers)


HARDWARE_PACING_NOTE = "hardware rig: paced by the wall clock (real time forced)"


def _run_scenario(
    scenario: Scenario,
    system: Any,
    handles: SystemHandles,
    log_path: Path | None,
    paced: bool,
    live: bool,
    bar: Any,
    workers: bool = True,
) -> RunResult:
    on_hardware = scenario.rig.kind == "hardware"
    events = _Events()
    if on_hardware:
        events.items.append({"t_s": 0.0, "level": "info", "text": HARDWARE_PACING_NOTE})
    duration_ns = scenario.duration_ns
    pacer = RealTime(rtf=scenario.timing.rtf) if paced else AsFastAsPossible()
    safety_stop: str | None = None
    start = time.perf_counter()
    log_ctx = (
        # a file-only log is encoded and written by a second process (hil.log.background): the same file
        RunLog(log_path, live=live, live_port=scenario.log.live_port, overwrite=True, background=not live)
        if (log_path is not None or live)
        else None
    )
    if log_path is not None:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    engine_dict: dict[str, Any]
    if log_ctx is None:
        log = None
        observers: list[Any] = [_EventObserver(events, None)]
        engine_dict, safety_stop, sim_time_s = _run(
            system, handles, observers, duration_ns, pacer, bar, events, None, workers
        )
        result = _result(scenario, handles, engine_dict, sim_time_s, start, safety_stop, events, None)
        return result
    log = log_ctx
    try:
        _derive_messages(log, handles)  # before the writer process forks (at open): it holds them
        log.open()
    except BaseException:  # e.g. the live port is taken: close what the build opened (the devices)
        log.close()
        for component in system.components.values():
            component.close()
        raise
    try:
        write_run_header(log, scenario)
        if on_hardware:
            log.event(0, HARDWARE_PACING_NOTE)
        observers = [_make_recorder(log, handles, events), _EventObserver(events, log)]
        try:
            engine_dict, safety_stop, sim_time_s = _run(
                system, handles, observers, duration_ns, pacer, bar, events, log, workers
            )
            result = _result(scenario, handles, engine_dict, sim_time_s, start, safety_stop, events, log_path)
        except BaseException as exc:
            write_run_result(log, {"error": f"{type(exc).__name__}: {exc}"})
            raise
        # the per-component timing totals are the 'timing' record (written by _run), not repeated here
        engine_record = {k: v for k, v in engine_dict.items() if k != "timing"}
        write_run_result(log, result.to_dict() | {"engine": engine_record})
    finally:
        closing = time.perf_counter()
        log.close()  # finalised on every exit path
    result.log_close_s = time.perf_counter() - closing
    return result


def _run(
    system: Any,
    handles: SystemHandles,
    observers: list[Any],
    duration_ns: int,
    pacer: Any,
    bar: Any,
    events: _Events,
    log: RunLog | None,
    workers: bool = True,
) -> tuple[dict[str, Any], str | None, float]:
    """The scheduler run; a diverged world (FloatingPointError) becomes a safety stop."""
    timing = [log.timing_observer] if log is not None else []
    try:
        scheduler = Scheduler(system, observers=observers, timing_observers=timing, workers=workers)
        engine = scheduler.run(duration_ns, pacer=pacer, progress=bar)
    except FloatingPointError as exc:
        t_ns = round(handles.world.t * 1e9)
        events.add(log, t_ns, f"safety stop: {exc}", "error")
        return {"deadline_misses": 0, "interrupted": False}, f"simulation diverged: {exc}", handles.world.t
    if engine.interrupted:
        events.add(log, engine.sim_time_ns, "interrupted (Ctrl-C)", "warning")
    if log is not None:
        log.timing_totals(engine.timing)
    return engine.to_dict(), None, engine.sim_time_s


def _result(
    scenario: Scenario,
    handles: SystemHandles,
    engine: dict[str, Any],
    sim_time_s: float,
    start: float,
    safety_stop: str | None,
    events: _Events,
    log_path: Path | None,
) -> RunResult:
    wall = time.perf_counter() - start
    m = _metrics(handles, int(engine.get("deadline_misses", 0)), safety_stop or events.safety_stop, events)
    m["interrupted"] = bool(engine.get("interrupted", False))
    return RunResult(
        scenario=scenario.name,
        sim_time_s=float(sim_time_s),
        wall_time_s=wall,
        rtf=sim_time_s / wall if wall > 0 else math.inf,
        metrics=m,
        log=str(log_path) if log_path is not None else None,
        engine=engine,
        rig=scenario.rig.kind,
    )
