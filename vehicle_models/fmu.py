"""FmuVehicle: any FMI 2.0 or 3.0 co-simulation FMU as a VehicleModel, through a small TOML mapping.

The mapping names which FMU variables are the pose, the twist, the wrench inputs, the initial pose and the
parameter start values, and the FMU's frame convention. The convention is converted here, once:

* ``frame = "zup"``: the FMU already uses the rig's world frame (z up) and a body frame x fwd, y left, z up.
* ``frame = "ned"``: marine NED world / FRD body axes (Fossen). The rig world frame is NED turned by pi about
  north, x_w = n, y_w = -e, z_w = -d (and FLU body = FRD turned by pi about x), so every vector maps through
  T = diag(1, -1, -1) and a rotation as R_w = T R_ned T.

Mapping file (TOML), see docs/vehicles.md::

    fmu = "auv_fmi2.fmu"                 # optional, relative to the mapping file
    frame = "ned"                        # "ned" | "zup"
    [outputs]
    position = { x = "n", y = "e", z = "d" }
    orientation = { w = "quat_w", x = "quat_x", y = "quat_y", z = "quat_z" }   # optional: body -> world
    linear_velocity = { x = "u", y = "v", z = "w" }                            # optional
    angular_velocity = { x = "p", y = "q", z = "r" }                           # optional
    velocity_frame = "body"              # "body" | "world"
    [inputs]
    wrench_frame = "body"                # "body" | "world": axes of the wrench inputs (about the origin)
    control_wrench = { fx = "tau_r_X", fy = "tau_r_Y", fz = "tau_r_Z", tx = "tau_r_K", ty = "tau_r_M",
                       tz = "tau_r_N" }  # (one line in TOML)
    external_wrench = { fx = "tau_d_X", ... }   # optional: else the arm reaction and disturbance are
                                                # added to control_wrench
    current = { x = "current_n", y = "current_e", z = "current_d" }           # optional
    [initial]                            # optional: parameters that put the vehicle at the reset pose
    position = { x = "n0", y = "e0", z = "d0" }
    orientation = { w = "q0_w", x = "q0_x", y = "q0_y", z = "q0_z" }
    [parameters]                         # optional: start values, by FMU variable name
    mass = 13.5

Wrench components that the mapping leaves out are not applied (a 3-DOF FMU has no torque inputs).
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import math
import operator
import os
import shutil
import tempfile
import tomllib
import weakref
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import fmpy
import numpy as np
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException, printLogMessage
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2True,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy
from fmpy.model_description import ModelDescription
from numpy.typing import NDArray

from hil.errors import BadInputError
from hil.frames import Pose
from vehicle_models.base import VehicleInputs, VehicleState
from vehicle_models.coupling import wrench_transform

Vec = NDArray[np.float64]

SUPPORTED_FMI_VERSIONS = ("2.0", "3.0")
FRAMES = ("ned", "zup")
_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")
_WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
_T_NED = np.diag([1.0, -1.0, -1.0])  # NED <-> z-up world, and FRD <-> FLU body


@dataclass(frozen=True)
class VehicleMapping:
    """Which FMU variables are what (see the module docstring for the TOML format)."""

    frame: str
    position: tuple[str, str, str]
    orientation: tuple[str, str, str, str] | None = None  # (w, x, y, z) body -> world
    linear_velocity: tuple[str, str, str] | None = None
    angular_velocity: tuple[str, str, str] | None = None
    velocity_frame: str = "body"
    wrench_frame: str = "body"
    control_wrench: dict[int, str] = field(default_factory=dict)  # wrench component 0..5 -> variable
    external_wrench: dict[int, str] | None = None
    current: tuple[str, str, str] | None = None
    initial_position: tuple[str, str, str] | None = None
    initial_orientation: tuple[str, str, str, str] | None = None
    parameters: dict[str, float] = field(default_factory=dict)
    fmu: Path | None = None
    controller: dict[str, Any] | None = None  # [controller]: settings of a station-keeping controller
    source: str = "mapping"

    @staticmethod
    def from_toml(path: Path | str) -> VehicleMapping:
        """Read and check a mapping file; BadInputError lists every problem found."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as e:
            raise BadInputError(f"cannot read mapping file {path}: {e}") from e
        except tomllib.TOMLDecodeError as e:
            raise BadInputError(f"mapping file {path} is not valid TOML: {e}") from e
        return VehicleMapping.from_dict(data, base_dir=path.parent, source=str(path))

    @staticmethod
    def from_dict(
        data: dict[str, Any], base_dir: Path | None = None, source: str = "mapping"
    ) -> VehicleMapping:
        """Build a mapping from parsed TOML; BadInputError lists every problem found."""
        problems: list[str] = []

        def table(key: str) -> dict[str, Any]:
            value = data.get(key, {})
            if not isinstance(value, dict):
                problems.append(f"[{key}] must be a table")
                return {}
            return value

        def names(
            where: str, value: Any, components: tuple[str, ...], partial: bool = False
        ) -> dict[str, str]:
            if not isinstance(value, dict):
                problems.append(f'{where} must be a table like {{ {components[0]} = "name", ... }}')
                return {}
            extra = sorted(set(value) - set(components))
            if extra:
                problems.append(f"{where} has unknown components {extra} (expected {list(components)})")
            missing = [c for c in components if c not in value]
            if missing and not partial:
                problems.append(f"{where} is missing components {missing}")
            for c, n in value.items():
                if not isinstance(n, str) or not n:
                    problems.append(f"{where}.{c} must be a variable name (a non-empty string)")
            return {c: n for c, n in value.items() if c in components and isinstance(n, str)}

        def vector(where: str, value: Any, components: tuple[str, ...]) -> tuple[str, ...] | None:
            if value is None:
                return None
            got = names(where, value, components)
            return tuple(got.get(c, "") for c in components)

        def wrench(where: str, value: Any) -> dict[int, str] | None:
            if value is None:
                return None
            got = names(where, value, _WRENCH, partial=True)
            if not got:
                problems.append(f"{where} maps no component")
            return {_WRENCH.index(c): n for c, n in got.items()}

        known_top = {"fmu", "frame", "outputs", "inputs", "initial", "parameters", "controller"}
        for key in sorted(set(data) - known_top):
            problems.append(f"unknown key {key!r} (expected one of {sorted(known_top)})")
        frame = data.get("frame")
        if frame not in FRAMES:
            problems.append(f"frame must be one of {list(FRAMES)}, got {frame!r}")
        outputs, inputs, initial = table("outputs"), table("inputs"), table("initial")
        for where, tab, allowed in (
            (
                "outputs",
                outputs,
                {"position", "orientation", "linear_velocity", "angular_velocity", "velocity_frame"},
            ),
            ("inputs", inputs, {"wrench_frame", "control_wrench", "external_wrench", "current"}),
            ("initial", initial, {"position", "orientation"}),
        ):
            for key in sorted(set(tab) - allowed):
                problems.append(f"[{where}] has unknown key {key!r} (expected one of {sorted(allowed)})")
        if "position" not in outputs:
            problems.append("[outputs] needs position = { x = ..., y = ..., z = ... }")
        for where, tab, key in (("outputs", outputs, "velocity_frame"), ("inputs", inputs, "wrench_frame")):
            if tab.get(key, "body") not in ("body", "world"):
                problems.append(f"{where}.{key} must be 'body' or 'world', got {tab.get(key)!r}")
        if "control_wrench" not in inputs:
            problems.append("[inputs] needs control_wrench = { fx = ..., ... } (the components the FMU has)")
        parameters = table("parameters")
        controller = table("controller") if "controller" in data else None
        if controller is not None:
            problems += _controller_problems(controller)
        for name, value in parameters.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                problems.append(f"parameters.{name} must be a finite number, got {value!r}")
        fmu = data.get("fmu")
        if fmu is not None and not isinstance(fmu, str):
            problems.append("fmu must be a path string")

        mapping = VehicleMapping(
            frame=frame if isinstance(frame, str) else "",
            position=vector("outputs.position", outputs.get("position", {}), _XYZ),
            orientation=vector("outputs.orientation", outputs.get("orientation"), _WXYZ),
            linear_velocity=vector("outputs.linear_velocity", outputs.get("linear_velocity"), _XYZ),
            angular_velocity=vector("outputs.angular_velocity", outputs.get("angular_velocity"), _XYZ),
            velocity_frame=outputs.get("velocity_frame", "body"),
            wrench_frame=inputs.get("wrench_frame", "body"),
            control_wrench=wrench("inputs.control_wrench", inputs.get("control_wrench", {})) or {},
            external_wrench=wrench("inputs.external_wrench", inputs.get("external_wrench")),
            current=vector("inputs.current", inputs.get("current"), _XYZ),
            initial_position=vector("initial.position", initial.get("position"), _XYZ),
            initial_orientation=vector("initial.orientation", initial.get("orientation"), _WXYZ),
            parameters={k: float(v) for k, v in parameters.items() if isinstance(v, int | float)},
            fmu=(base_dir or Path.cwd()) / fmu if isinstance(fmu, str) else None,
            controller=controller,
            source=source,
        )
        if problems:
            raise BadInputError(_problem_list(f"mapping {source}", problems))
        return mapping

    def outputs(self) -> list[str]:
        """Output variables in the order FmuVehicle reads them."""
        return [*self.position, *(self.orientation or ()), *(self.linear_velocity or ()),
                *(self.angular_velocity or ())]  # fmt: skip

    def inputs(self) -> list[str]:
        """Input variables in the order FmuVehicle writes them at every step."""
        return [*self.control_wrench.values(), *(self.external_wrench or {}).values()]


CONTROLLER_KEYS = {
    "inertia": "6 positive numbers: the diagonal of the vehicle's mass matrix (kg, kg m^2), body axes",
    "net_weight_n": "weight minus buoyancy in N (> 0 sinks), fed forward; default 0",
    "bandwidth_rad_s": "closed-loop pole of each axis, rad/s",
    "max_force_n": "per-axis force limit, N",
    "max_torque_nm": "per-axis torque limit, N m",
}


def _controller_problems(table: dict[str, Any]) -> list[str]:
    """What is wrong with a mapping's [controller] table (see CONTROLLER_KEYS)."""
    problems = [f"controller.{k} is unknown (expected {sorted(CONTROLLER_KEYS)})" for k in table if k not in
                CONTROLLER_KEYS]  # fmt: skip
    inertia = table.get("inertia")
    if inertia is None:
        problems.append(f"controller.inertia is missing: {CONTROLLER_KEYS['inertia']}")
    elif not (isinstance(inertia, list) and len(inertia) == 6 and all(
            isinstance(x, int | float) and not isinstance(x, bool) and x > 0 for x in inertia)):  # fmt: skip
        problems.append(f"controller.inertia must be {CONTROLLER_KEYS['inertia']}, got {inertia!r}")
    for key in ("net_weight_n", "bandwidth_rad_s", "max_force_n", "max_torque_nm"):
        value = table.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            problems.append(f"controller.{key} must be a number, got {value!r}")
    return problems


def _problem_list(subject: str, problems: list[str]) -> str:
    return f"{subject}: {len(problems)} problem(s):\n" + "\n".join(f"  - {p}" for p in problems)


def check_fmu_for_vehicle(path: Path, md: ModelDescription, mapping: VehicleMapping) -> list[str]:
    """Everything that keeps FMU ``path`` from working with ``mapping``: FMI version, co-simulation, binary,
    unknown variables, wrong causality or type. Empty if all is well."""
    problems: list[str] = []
    if md.fmiVersion not in SUPPORTED_FMI_VERSIONS:
        return [
            f"unsupported FMI version {md.fmiVersion} "
            f"(FmuVehicle supports {', '.join(SUPPORTED_FMI_VERSIONS)})"
        ]
    if md.coSimulation is None:
        kinds = "model exchange" if md.modelExchange is not None else "no interface type"
        return [f"the FMU is {kinds} only; FmuVehicle needs a co-simulation FMU (<CoSimulation> element)"]
    identifier = md.coSimulation.modelIdentifier
    platform_dir = fmpy.platform if md.fmiVersion == "2.0" else fmpy.platform_tuple
    binary = f"binaries/{platform_dir}/{identifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if binary not in names:
        present = sorted({n for n in names if n.startswith("binaries/") and not n.endswith("/")})
        problems.append(
            f"missing platform binary {binary} for this machine (the FMU has: {present or 'none'})"
        )

    by_name = {v.name: v for v in md.modelVariables}
    real = "Real" if md.fmiVersion == "2.0" else "Float64"

    def expect(names: list[str], causalities: tuple[str, ...], role: str) -> None:
        for n in names:
            v = by_name.get(n)
            if v is None:
                problems.append(f"{role} variable {n!r} does not exist in the FMU")
            elif v.causality not in causalities:
                problems.append(
                    f"{role} variable {n!r} has causality {v.causality!r}, needs {' or '.join(causalities)}"
                )
            elif v.type != real:
                problems.append(
                    f"{role} variable {n!r} is of type {v.type}, FmuVehicle maps {real} variables only"
                )
            elif v.causality == "parameter" and v.variability == "constant":
                problems.append(f"{role} variable {n!r} is a constant and cannot be set")

    expect(mapping.outputs(), ("output",), "output")
    expect(mapping.inputs(), ("input",), "input")
    expect([*(mapping.current or ())], ("input", "parameter"), "current")
    expect(
        [*(mapping.initial_position or ()), *(mapping.initial_orientation or ())], ("parameter",), "initial"
    )
    expect(list(mapping.parameters), ("parameter", "input"), "parameter")
    return problems


class FmuVehicle:
    """A vehicle whose dynamics are any FMI 2.0 / 3.0 co-simulation FMU (the VehicleModel protocol).

    fmu_path: the .fmu (None: the mapping's ``fmu`` entry). mapping: a VehicleMapping or a mapping TOML path.
    parameters: start values overriding the mapping's [parameters]. arm_mount: the arm_base pose in the
    vehicle (body, z-up) frame, for paper eq. (14). current: a constant water current in world axes (m/s),
    if the mapping has a current input.
    """

    def __init__(
        self,
        fmu_path: Path | str | None,
        mapping: VehicleMapping | Path | str,
        parameters: dict[str, float] | None = None,
        arm_mount: Pose | None = None,
        current: Vec | None = None,
        rate_hz: float = 33.0,
        instance_name: str = "vehicle",
    ) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.mapping = mapping if isinstance(mapping, VehicleMapping) else VehicleMapping.from_toml(mapping)
        if fmu_path is None:
            if self.mapping.fmu is None:
                raise BadInputError(f"no FMU given and mapping {self.mapping.source} names none (fmu = ...)")
            fmu_path = self.mapping.fmu
        self.fmu_path = Path(fmu_path)
        self.rate_hz = float(rate_hz)
        self.arm_mount = arm_mount if arm_mount is not None else Pose()
        self._current = np.zeros(3) if current is None else _finite(current, "current", (3,))
        if current is not None and self.mapping.current is None:
            raise BadInputError(
                f"a current was given but mapping {self.mapping.source} maps no current input"
            )
        if not self.fmu_path.is_file():
            raise BadInputError(f"no such FMU file: {self.fmu_path}")
        version = _fmi_version(self.fmu_path)
        if version not in SUPPORTED_FMI_VERSIONS:
            raise BadInputError(
                f"FMU {self.fmu_path.name}: unsupported FMI version {version} "
                f"(FmuVehicle supports {', '.join(SUPPORTED_FMI_VERSIONS)})"
            )
        try:
            self.model_description = read_model_description(str(self.fmu_path), validate=False)
        except Exception as e:  # fmpy raises plain Exceptions for a broken archive or XML
            raise BadInputError(f"{self.fmu_path} is not a readable FMU: {e}") from e
        md = self.model_description
        self._parameters = {**self.mapping.parameters, **(parameters or {})}
        problems = check_fmu_for_vehicle(self.fmu_path, md, self.mapping)
        by_name = {v.name: v for v in md.modelVariables}
        for name, value in (parameters or {}).items():
            if name not in by_name or by_name[name].causality not in ("parameter", "input"):
                problems.append(f"parameter override {name!r} is not a parameter of the FMU")
            elif not math.isfinite(value):
                problems.append(f"parameter override {name!r} is not finite: {value}")
        if problems:
            raise BadInputError(
                _problem_list(f"FMU {self.fmu_path.name} with mapping {self.mapping.source}", problems)
            )
        self._vr = {v.name: v.valueReference for v in md.modelVariables}
        real = "Real" if md.fmiVersion == "2.0" else "Float64"
        self._start = {
            v.name: float(v.start) for v in md.modelVariables if v.start is not None and v.type == real
        }
        self._T = _T_NED if self.mapping.frame == "ned" else np.eye(3)
        self._unzip_dir = Path(tempfile.mkdtemp(prefix="vms-hil-fmu-"))
        fmpy.extract(str(self.fmu_path), unzipdir=str(self._unzip_dir))
        self._fmu: FMU2Slave | FMU3Slave | None = None
        self._log = _FmuLog(self.fmu_path.name)
        self._fmi3 = md.fmiVersion == "3.0"
        self._instance_name = instance_name
        self._setup_io()
        self._time = 0.0
        self._offset = [0.0, 0.0, 0.0]  # world position of the reset pose minus the FMU's own (no [initial])
        self._state: VehicleState | None = None

    # ---- public ----

    @property
    def parameters(self) -> dict[str, float]:
        """Effective parameter values: FMU start values with the mapping's and the caller's overrides."""
        return {**self._start, **self._parameters}

    @property
    def state(self) -> VehicleState:
        """The state after the last reset or step."""
        if self._state is None:
            raise RuntimeError("call reset(pose) before using the vehicle")
        return self._state

    @property
    def fmu(self) -> FMU2Slave | FMU3Slave:
        """The FMPy slave (for save/restore of the FMU state and for tests)."""
        if self._fmu is None:
            raise RuntimeError("call reset(pose) before using the vehicle")
        return self._fmu

    def set_current(self, current_world: Vec) -> None:
        """A constant water current (world axes, m/s) from now on (needs a mapped current input)."""
        if self.mapping.current is None:
            raise BadInputError(f"mapping {self.mapping.source} maps no current input")
        self._current = _finite(current_world, "current_world", (3,))
        if self._fmu is not None:
            self._set(list(self.mapping.current), self._T @ self._current)

    def reset(self, pose: Pose) -> None:
        """(Re)instantiate and initialise the FMU at rest at ``pose`` (world, z-up)."""
        self._free()
        md = self.model_description
        cls = FMU3Slave if self._fmi3 else FMU2Slave
        self._log.clear()
        cwd = os.getcwd()
        try:
            try:
                self._fmu = cls(
                    guid=md.guid,
                    unzipDirectory=str(self._unzip_dir),
                    modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=self._instance_name,
                )
            finally:
                # FMPy changes into the binary's folder to load it, and stays there if loading fails
                os.chdir(cwd)
            if self._fmi3:
                self._fmu.instantiate(logMessage=self._log.fmi3_callback)
            else:
                self._fmu.instantiate(callbacks=self._log.fmi2_callbacks)
                self._fmu.setupExperiment(startTime=0.0)
            for name, value in self._parameters.items():
                self._set([name], [value])
            if self.mapping.current is not None:
                self._set(list(self.mapping.current), self._T @ self._current)
            if self.mapping.initial_position is not None:
                self._set(list(self.mapping.initial_position), self._T @ pose.position)
            if self.mapping.initial_orientation is not None:
                q_xyzw = Pose(np.zeros(3), self._T @ pose.rotation @ self._T).quat_xyzw()
                self._set(list(self.mapping.initial_orientation), [q_xyzw[3], *q_xyzw[:3]])
            if self._fmi3:
                self._fmu.enterInitializationMode(startTime=0.0)
            else:
                self._fmu.enterInitializationMode()
            self._fmu.exitInitializationMode()
        except Exception as e:  # FMPy: OSError/AttributeError loading the binary, FMICallException, Exception
            self._free()  # an instance that failed to initialise is not stepped
            raise BadInputError(
                f"FMU {self.fmu_path.name} failed to initialise ({e}); "
                f"its log: {self._log.text() or '(empty)'}"
            ) from e
        self._time = 0.0
        self._offset = [0.0, 0.0, 0.0]
        state = self._read()
        if self.mapping.initial_position is None:
            self._offset = (pose.position - state.pose.position).tolist()
        if self.mapping.initial_orientation is None and not np.allclose(state.pose.rotation, pose.rotation,
                                                                         atol=1e-9):  # fmt: skip
            raise BadInputError(
                f"mapping {self.mapping.source} has no [initial] orientation, so the vehicle can only start "
                "at the FMU's own initial orientation"
            )
        self._state = self._read()

    def step(self, dt: float, inputs: VehicleInputs) -> VehicleState:
        """One communication step of ``dt`` s with the arm reaction (eq. 14), disturbance, control wrench."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0 and finite, got {dt}")
        if self._state is None:
            raise RuntimeError("call reset(pose) before using the vehicle")
        # This runs in the 33 Hz loop: 3-vectors are handled as Python floats, which is several times faster
        # than numpy for arrays this small. t = diag(T) flips z-up/FLU axes into NED/FRD ones (or keeps them).
        t0, t1, t2 = self._t
        R = self._R_world  # body (FLU) -> world (z-up), row-major
        external = (self._arm_to_fmu_body @ np.asarray(inputs.arm_wrench, dtype=float)).tolist()  # eq. (14)
        d = np.asarray(inputs.disturbance, dtype=float).tolist()
        for k in (0, 3):  # disturbance (world) into FMU body axes: T R^T d
            x, y, z = d[k], d[k + 1], d[k + 2]
            external[k] += t0 * (R[0] * x + R[3] * y + R[6] * z)
            external[k + 1] += t1 * (R[1] * x + R[4] * y + R[7] * z)
            external[k + 2] += t2 * (R[2] * x + R[5] * y + R[8] * z)
        if inputs.control_wrench is None:
            control = [0.0] * 6
        else:
            c = np.asarray(inputs.control_wrench, dtype=float).tolist()
            control = [t0 * c[0], t1 * c[1], t2 * c[2], t0 * c[3], t1 * c[4], t2 * c[5]]
        if self._external_in_control:
            control = [a + b for a, b in zip(control, external, strict=True)]
        wrenches = control + external
        if self._world_wrench:  # the FMU wants world axes: FMU body -> FMU world is T R T
            for k in (0, 3, 6, 9):
                x, y, z = t0 * wrenches[k], t1 * wrenches[k + 1], t2 * wrenches[k + 2]
                wrenches[k] = t0 * (R[0] * x + R[1] * y + R[2] * z)
                wrenches[k + 1] = t1 * (R[3] * x + R[4] * y + R[5] * z)
                wrenches[k + 2] = t2 * (R[6] * x + R[7] * y + R[8] * z)
        values = self._pick_inputs(wrenches)
        if not math.isfinite(sum(values)):
            self._raise_non_finite(inputs)
        self._in_c[:] = values
        self._write_inputs()
        try:
            if self._fmi3:
                self._fmu.doStep(currentCommunicationPoint=self._time, communicationStepSize=dt)
            else:  # FMPy's fmi2DoStep itself (its doStep passes these same arguments on)
                self._fmu.fmi2DoStep(self._fmu.component, self._time, dt, fmi2True)
        except FMICallException as e:
            raise RuntimeError(
                f"FMU {self.fmu_path.name}: doStep at t = {self._time:.6g} s failed; "
                f"its log: {self._log.text()}"
            ) from e
        self._time += dt
        self._state = self._read()
        return self._state

    def _raise_non_finite(self, inputs: VehicleInputs) -> None:
        for name in ("arm_wrench", "disturbance", "control_wrench"):
            value = getattr(inputs, name)
            if value is not None:
                _finite(value, f"inputs.{name}", (6,))
        raise ValueError("the wrench inputs overflowed to a non-finite value")

    def close(self) -> None:
        """Free the FMU instance and its unpacked files."""
        self._free()
        shutil.rmtree(self._unzip_dir, ignore_errors=True)

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ---- internals ----

    def _setup_io(self) -> None:
        m = self.mapping
        # wrench inputs: a 12-vector [control (6); external (6)] in FMU axes, picked by index into the inputs
        in_names = [m.control_wrench[i] for i in sorted(m.control_wrench)]
        in_idx = sorted(m.control_wrench)
        if m.external_wrench:
            in_names += [m.external_wrench[i] for i in sorted(m.external_wrench)]
            in_idx += [6 + i for i in sorted(m.external_wrench)]
        self._in_idx = np.array(in_idx, dtype=np.intp)
        out_names = m.outputs()
        self._in_vr = (ctypes.c_uint32 * len(in_names))(*(self._vr[n] for n in in_names))
        self._in_c = (ctypes.c_double * len(in_names))()
        self._out_vr = (ctypes.c_uint32 * len(out_names))(*(self._vr[n] for n in out_names))
        self._out_c = (ctypes.c_double * len(out_names))()
        n_or = 4 if m.orientation else 0
        n_lin = 3 if m.linear_velocity else 0
        n_ang = 3 if m.angular_velocity else 0
        self._slices = (slice(0, 3), slice(3, 3 + n_or), slice(3 + n_or, 3 + n_or + n_lin),
                        slice(3 + n_or + n_lin, 3 + n_or + n_lin + n_ang))  # fmt: skip
        self._t = tuple(float(s) for s in np.diag(self._T))  # the axis signs of T (T is diagonal)
        T6 = np.kron(np.eye(2), self._T)
        self._arm_to_fmu_body = T6 @ wrench_transform(self.arm_mount)
        self._world_wrench = m.wrench_frame == "world"
        self._body_velocity = m.velocity_frame == "body"
        self._R_world = _IDENTITY
        self._in_idx = self._in_idx.tolist()
        # the mapped inputs' values out of the 12-vector, as a tuple (itemgetter of one index gives the item)
        idx = tuple(self._in_idx)
        self._pick_inputs = operator.itemgetter(*idx) if len(idx) > 1 else lambda w: tuple(w[i] for i in idx)
        self._external_in_control = m.external_wrench is None  # no external inputs: added to the control

    def _write_inputs(self) -> None:
        n = len(self._in_c)
        if n == 0:
            return
        fmu = self._fmu
        if self._fmi3:
            fmu.fmi3SetFloat64(fmu.component, self._in_vr, n, self._in_c, n)
        else:
            fmu.fmi2SetReal(fmu.component, self._in_vr, n, self._in_c)

    def _read(self) -> VehicleState:
        fmu = self._fmu
        n = len(self._out_c)
        if self._fmi3:
            fmu.fmi3GetFloat64(fmu.component, self._out_vr, n, self._out_c, n)
        else:
            fmu.fmi2GetReal(fmu.component, self._out_vr, n, self._out_c)
        out = self._out_c[:]
        t0, t1, t2 = self._t
        s_pos, s_or, s_lin, s_ang = self._slices
        if self.mapping.orientation:
            # R_world = T R_fmu T is the rotation of the quaternion with its vector part flipped by T
            w, x, y, z = out[s_or]
            R = _rotation_wxyz(w, t0 * x, t1 * y, t2 * z)
        else:
            R = _IDENTITY
        self._R_world = R
        px, py, pz = out[s_pos]
        ox, oy, oz = self._offset
        # position (3), R (9, row-major), twist (6) in one array; the state's arrays are views of it
        state = [t0 * px + ox, t1 * py + oy, t2 * pz + oz, *R]
        for s in (s_lin, s_ang):
            if s.stop == s.start:
                state += (0.0, 0.0, 0.0)
                continue
            x, y, z = out[s]
            x, y, z = t0 * x, t1 * y, t2 * z
            if self._body_velocity:
                x, y, z = (
                    R[0] * x + R[1] * y + R[2] * z,
                    R[3] * x + R[4] * y + R[5] * z,
                    R[6] * x + R[7] * y + R[8] * z,
                )
            state += (x, y, z)
        a = np.array(state)
        return VehicleState(Pose(a[0:3], a[3:12].reshape(3, 3)), a[12:18])

    def _set(self, names: list[str], values: Any) -> None:
        vrs = [self._vr[n] for n in names]
        vals = [float(x) for x in values]
        if self._fmi3:
            self._fmu.setFloat64(vrs, vals)
        else:
            self._fmu.setReal(vrs, vals)

    def _free(self) -> None:
        if self._fmu is None:
            return
        fmu, self._fmu = self._fmu, None
        if not getattr(fmu, "component", None):  # instantiate failed: only the library is loaded
            fmu.freeLibrary()
            return
        try:
            fmu.terminate()
        except Exception:  # an FMU in the error state may refuse; freeing is what matters
            pass
        fmu.freeInstance()


_LOGGER = logging.getLogger(__name__)


def _route_fmi2_log(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    """The one Python FMI 2.0 logger of the process (see _FmuLog); FMPy's own FMUs keep FMPy's printing."""
    sink = _FMI2_SINKS.get(env or 0)
    if sink is None:
        printLogMessage(env, instance, status, category, message)
    else:
        sink.add(status, message)


# FMPy's C logger proxy (it formats the variadic FMI 2.0 message) remembers ONE Python logger per process,
# the one of the last callbacks structure passed to addLoggerProxy. Every _FmuLog therefore hands it this same
# module-lifetime function, which routes each message by the componentEnvironment the FMU passes back.
_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_route_fmi2_log)
_FMI2_SINKS: weakref.WeakValueDictionary[int, _FmuLog] = weakref.WeakValueDictionary()


class _FmuLog:
    """Collects an FMU's log messages (for error reports) and forwards them to Python logging."""

    _next_id = itertools.count(1)

    def __init__(self, fmu_name: str, keep: int = 20) -> None:
        self.fmu_name = fmu_name
        self.keep = keep
        self.messages: list[str] = []
        self._id = next(self._next_id)
        _FMI2_SINKS[self._id] = self
        self.fmi2_callbacks = fmi2CallbackFunctions()
        self.fmi2_callbacks.logger = _FMI2_LOGGER
        self.fmi2_callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.fmi2_callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.fmi2_callbacks.componentEnvironment = self._id
        addLoggerProxy(ctypes.byref(self.fmi2_callbacks))
        self.fmi3_callback = self._fmi3  # FMI 3.0 messages are not variadic: no proxy

    def add(self, status: int, message: bytes) -> None:
        text = message.decode("utf-8", errors="replace")
        self.messages = [*self.messages[-self.keep + 1 :], text]
        _LOGGER.log(logging.WARNING if status >= 1 else logging.DEBUG, "%s: %s", self.fmu_name, text)

    def _fmi3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self.add(status, message)

    def clear(self) -> None:
        self.messages = []

    def text(self) -> str:
        return " | ".join(self.messages)


_IDENTITY = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]


def _rotation_wxyz(w: float, x: float, y: float, z: float) -> list[float]:
    """Rotation matrix (row-major, 9 floats) of a quaternion (w, x, y, z), normalised first."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip


def _fmi_version(path: Path) -> str:
    """The fmiVersion attribute of an FMU's modelDescription.xml (read before FMPy parses the rest)."""
    try:
        with zipfile.ZipFile(path) as zf:
            root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    except (zipfile.BadZipFile, KeyError, ElementTree.ParseError, OSError) as e:
        raise BadInputError(f"{path} is not a readable FMU: {e}") from e
    return root.get("fmiVersion", "(none)")


def _finite(value: Any, name: str, shape: tuple[int, ...]) -> Vec:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf: {a}")
    return a
