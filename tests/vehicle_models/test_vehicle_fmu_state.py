"""FmuVehicle's per-step exchange with the FMU against the FMU's own variables read back through FMPy and
converted here with numpy and scipy: the wrench inputs written (eq. (14), the disturbance, the NED flip)
and the state read (pose, twist), for the full AUV mapping and for a mapping of one input."""

import math
import tomllib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fmus.auv import MAPPING, parameter_set
from hil.frames import Pose
from vehicle_models.base import VehicleInputs
from vehicle_models.coupling import wrench_transform
from vehicle_models.fmu import FmuVehicle, VehicleMapping

T = np.diag([1.0, -1.0, -1.0])  # z-up world / FLU body <-> NED / FRD (the mapping's frame = "ned")
DT = 1 / 33


def _read(vehicle: FmuVehicle, names: list[str]) -> np.ndarray:
    vr = {v.name: v.valueReference for v in vehicle.model_description.modelVariables}
    return np.array(vehicle.fmu.getReal([vr[n] for n in names]))


def test_state_and_inputs_equal_the_fmu_s_variables_converted_with_numpy(fmu_dir):
    mount = Pose.from_rpy([0.2, -0.1, -0.15], [0.1, 0.0, math.pi / 2])
    vehicle = FmuVehicle(
        fmu_dir / "auv_fmi2.fmu", MAPPING, parameters=parameter_set("rexrov").parameters, arm_mount=mount
    )
    vehicle.reset(Pose.from_rpy([1.0, -2.0, -5.0], [0.05, -0.1, 0.7]))
    rng = np.random.default_rng(2)
    m = vehicle.mapping
    states = []
    try:
        for _ in range(20):
            f_b, d, c = rng.normal(0, 50.0, 6), rng.normal(0, 20.0, 6), rng.normal(0, 500.0, 6)
            R_before = vehicle.state.pose.rotation
            state = vehicle.step(DT, VehicleInputs(arm_wrench=f_b, disturbance=d, control_wrench=c))
            states.append((state, state.pose.position.copy(), state.pose.rotation.copy(), state.twist.copy()))
            # inputs: control T c; external T6 X(mount) f_b (eq. (14)) + T R^T d (world -> FMU body axes)
            T6 = np.kron(np.eye(2), T)
            external = (
                T6 @ wrench_transform(mount) @ f_b + np.r_[T @ R_before.T @ d[:3], T @ R_before.T @ d[3:]]
            )
            written = _read(
                vehicle, [m.control_wrench[k] for k in range(6)] + [m.external_wrench[k] for k in range(6)]
            )
            np.testing.assert_allclose(written[:6], T6 @ c, rtol=0, atol=1e-12)
            np.testing.assert_allclose(written[6:], external, rtol=0, atol=1e-9)
            # state: position T p_ned, rotation T R(q) T, twist R_world T (u, v, w) and R_world T (p, q, r)
            out = _read(vehicle, m.outputs())
            R_world = T @ Rotation.from_quat([*out[4:7], out[3]]).as_matrix() @ T
            np.testing.assert_allclose(state.pose.position, T @ out[0:3], rtol=0, atol=1e-12)
            np.testing.assert_allclose(state.pose.rotation, R_world, rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                state.twist, np.r_[R_world @ T @ out[7:10], R_world @ T @ out[10:13]], atol=1e-12
            )
    finally:
        vehicle.close()
    # each step's state is its own: later steps leave an earlier state's arrays as they were
    for state, position, rotation, twist in states:
        assert np.array_equal(state.pose.position, position) and np.array_equal(state.pose.rotation, rotation)
        assert np.array_equal(state.twist, twist)
    assert np.linalg.norm(states[-1][1] - states[0][1]) > 1e-4  # it moved


def test_a_mapping_of_one_input_gets_the_summed_wrench_component(fmu_dir):
    # only surge mapped, no external input: the one value written is the control fx plus the external fx
    # (eq. (14)'s f_b moved to the vehicle origin, NED x = x)
    data = tomllib.loads(MAPPING.read_text())
    data["inputs"] = {"wrench_frame": "body", "control_wrench": {"fx": "tau_r_X"}}
    mapping = VehicleMapping.from_dict(data, base_dir=MAPPING.parent)
    mount = Pose.from_rpy([0.3, 0.0, -0.2], [0.0, 0.0, 0.4])
    vehicle = FmuVehicle(
        fmu_dir / "auv_fmi2.fmu", mapping, parameters=parameter_set("rexrov").parameters, arm_mount=mount
    )
    vehicle.reset(Pose(np.array([0.0, 0.0, -5.0])))
    try:
        f_b, c = np.array([30.0, -10.0, 5.0, 1.0, 2.0, -3.0]), np.array([120.0, 7.0, 8.0, 9.0, 1.0, 2.0])
        vehicle.step(DT, VehicleInputs(arm_wrench=f_b, control_wrench=c))
        (fx,) = _read(vehicle, ["tau_r_X"])
        assert fx == pytest.approx(c[0] + (wrench_transform(mount) @ f_b)[0], abs=1e-12)
        assert _read(vehicle, ["tau_r_Y", "tau_d_X"]).tolist() == [0.0, 0.0]  # not mapped: left at 0
    finally:
        vehicle.close()
