"""AuvVehicle: the AUV FMU under its 33 Hz station-keeping / trajectory-tracking controller."""

import math

import numpy as np
import pytest

from hil.frames import Pose
from vehicle_models.auv import AuvVehicle, StationKeepingController, StationKeepingParams
from vehicle_models.base import VehicleInputs, VehicleModel, VehicleState

DT = 1 / 33


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_bluerov2_holds_position_within_5mm_under_a_10n_disturbance(fmu_dir, axis):
    """Expected peak from the design: with the closed-loop poles at -w (w = 8 rad/s) the PID's response to a
    force step F on the mass M is x(t) = F/M t^2 e^{-wt} / 2, peaking at 2 F e^-2 / (M w^2) = 2.1 mm for
    F = 10 N, M = 13.5 + 6.36 kg (surge); the disturbance is applied from t = 0 (a step) and held."""
    auv = AuvVehicle("bluerov2_heavy", fmu_dir=fmu_dir)
    assert isinstance(auv, VehicleModel)
    home = Pose.from_rpy([0.5, -0.3, -2.0], [0.0, 0.0, 0.7])
    auv.reset(home)
    disturbance = np.zeros(6)
    disturbance[axis] = 10.0
    errors = []
    for _ in range(round(20 / DT)):
        state = auv.step(DT, VehicleInputs(setpoint=home, disturbance=disturbance))
        errors.append(np.linalg.norm(state.pose.position - home.position))
    auv.close()
    assert max(errors) < 0.005
    assert errors[-1] < 1e-6  # the integrator removes the steady-state error
    assert max(errors) > 1e-4  # the disturbance did push it


def test_trajectory_tracking_follows_a_smooth_setpoint_path(fmu_dir):
    """A 1 m, 90 deg-yaw move along a quintic min-jerk profile over 8 s (any smooth spline would do)."""
    auv = AuvVehicle("bluerov2_heavy", fmi_version=3, fmu_dir=fmu_dir)
    start = Pose.from_rpy([0.0, 0.0, -1.0], [0.0, 0.0, 0.0])
    auv.reset(start)
    goal_p, goal_yaw, T = np.array([1.0, 0.5, -1.2]), math.pi / 2, 8.0
    worst = 0.0
    for k in range(1, round(12 / DT) + 1):
        s = min(k * DT / T, 1.0)
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        setpoint = Pose.from_rpy(start.position + blend * (goal_p - start.position), [0, 0, blend * goal_yaw])
        state = auv.step(DT, VehicleInputs(setpoint=setpoint))
        worst = max(worst, np.linalg.norm(state.pose.position - setpoint.position))
    auv.close()
    assert worst < 0.01
    assert state.pose.position == pytest.approx(goal_p, abs=1e-3)
    assert state.pose.rpy()[2] == pytest.approx(goal_yaw, abs=1e-3)


def test_thrust_saturates_per_body_axis(fmu_dir):
    auv = AuvVehicle("bluerov2_heavy", fmu_dir=fmu_dir)
    auv.reset(Pose())
    auv.step(DT, VehicleInputs(setpoint=Pose(np.array([10.0, 0.0, 0.0]))))  # 10 m away: saturates surge
    assert auv.last_control_wrench[0] == pytest.approx(100.0)  # bluerov2_heavy.toml max_force_n
    assert auv.controller.saturated
    auv.close()


def test_controller_gains_and_net_weight_feed_forward():
    ctrl = StationKeepingController(
        np.full(6, 2.0), net_weight=5.0, params=StationKeepingParams(2.0, 1e3, 1e3)
    )
    assert (ctrl.kp, ctrl.kd, ctrl.ki) == (12.0, 6.0, 8.0)  # (s + 2)^3 = s^3 + 6 s^2 + 12 s + 8
    at_rest = VehicleState(Pose(), np.zeros(6))
    # at the setpoint the only output is the net weight held up (world +z), seen in body axes
    assert ctrl.update(DT, at_rest, Pose()) == pytest.approx([0, 0, 5.0, 0, 0, 0])
    # 1 cm below the setpoint: mass * (kp e + ki e dt) more upwards
    ctrl.reset(Pose())
    above = Pose(np.array([0.0, 0.0, 0.01]))
    assert ctrl.update(DT, at_rest, above)[2] == pytest.approx(5.0 + 2.0 * (12.0 * 0.01 + 8.0 * 0.01 * DT))
    with pytest.raises(ValueError, match="bandwidth_rad_s must be > 0"):
        StationKeepingParams(bandwidth_rad_s=0.0)


class _NumpyStationKeeping:
    """The controller's law as numpy expressions (its implementation before it moved to Python floats):
    the reference the float implementation must equal to the bit."""

    def __init__(self, inertia: np.ndarray, net_weight: float, params: StationKeepingParams) -> None:
        from hil.frames import rotation_vector

        self.log = rotation_vector
        self.inertia, self.net_weight = inertia, net_weight
        w = params.bandwidth_rad_s
        self.kp, self.kd, self.ki = 3 * w * w, 3 * w, w**3
        self.limit = np.array([params.max_force_n] * 3 + [params.max_torque_nm] * 3)
        self.integral, self.last, self.last_velocity, self.history, self.saturated = (
            np.zeros(6),
            Pose(),
            None,
            False,
            False,
        )

    def update(self, dt: float, state: VehicleState, setpoint: Pose) -> np.ndarray:
        if self.history:
            velocity_d = np.concatenate(
                (
                    (setpoint.position - self.last.position) / dt,
                    self.log(setpoint.rotation @ self.last.rotation.T) / dt,
                )
            )
            accel_d = (velocity_d - self.last_velocity) / dt
        else:
            velocity_d, accel_d = np.zeros(6), np.zeros(6)
        self.last, self.last_velocity, self.history = setpoint, velocity_d, True
        R = state.pose.rotation
        error = np.concatenate((setpoint.position - state.pose.position, self.log(setpoint.rotation @ R.T)))
        if not self.saturated:
            self.integral += error * dt
        accel = accel_d + self.kd * (velocity_d - state.twist) + self.kp * error + self.ki * self.integral
        wrench = self.inertia * np.concatenate((R.T @ accel[:3], R.T @ accel[3:]))
        wrench[:3] += R.T @ np.array([0.0, 0.0, self.net_weight])
        clipped = np.clip(wrench, -self.limit, self.limit)
        self.saturated = bool(np.any(clipped != wrench))
        return clipped


def _controller_and_numpy_reference() -> tuple[StationKeepingController, _NumpyStationKeeping]:
    """The float controller (reset at the origin) and its numpy form, on the same inertia and gains."""
    inertia, params = (
        np.array([800.0, 900.0, 1000.0, 300.0, 400.0, 500.0]),
        StationKeepingParams(1.5, 3e3, 1.5e3),
    )
    ctrl, ref = StationKeepingController(inertia, 12.0, params), _NumpyStationKeeping(inertia, 12.0, params)
    ctrl.reset(Pose())
    return ctrl, ref


def test_controller_equals_its_numpy_expressions_to_the_bit():
    # 300 ticks of random setpoints and states (rotations of up to ~3 rad every fifth tick: errors that
    # saturate and so freeze the integrator; small ones between): the float implementation against the
    # numpy one above.
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    ctrl, ref = _controller_and_numpy_reference()
    saturated = 0
    for k in range(300):
        scale = 1.0 if k % 5 == 0 else 1e-3  # every fifth tick far off (saturating), the others close
        setpoint = Pose(
            rng.normal(0.0, scale, 3), Rotation.from_rotvec(rng.normal(0.0, scale, 3)).as_matrix()
        )
        pose = Pose(rng.normal(0.0, scale, 3), Rotation.from_rotvec(rng.normal(0.0, scale, 3)).as_matrix())
        state = VehicleState(pose, rng.normal(0.0, 0.3 * scale, 6))
        out, expected = ctrl.update(DT, state, setpoint), ref.update(DT, state, setpoint)
        assert out.tolist() == expected.tolist()
        assert ctrl.saturated == ref.saturated
        saturated += ctrl.saturated
    assert 0 < saturated < 300  # both branches of the conditional integration were taken


def test_controller_with_held_setpoints_equals_its_numpy_expressions_to_the_bit():
    # The path holds its setpoint object for many steps (the controller reuses what it computed from it at
    # its first repeat) and now and then gives a new one; None holds the last. Against the numpy form,
    # which recomputes everything from the same setpoint at every step.
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(6)
    ctrl, ref = _controller_and_numpy_reference()
    setpoint = Pose()
    for k in range(200):
        if k % 17 == 0:  # a new setpoint object
            setpoint = Pose(
                rng.normal(0.0, 0.05, 3), Rotation.from_rotvec(rng.normal(0.0, 0.05, 3)).as_matrix()
            )
        pose = Pose(rng.normal(0.0, 0.05, 3), Rotation.from_rotvec(rng.normal(0.0, 0.05, 3)).as_matrix())
        state = VehicleState(pose, rng.normal(0.0, 0.02, 6))
        given = None if k % 17 == 5 else setpoint
        out, expected = ctrl.update(DT, state, given), ref.update(DT, state, setpoint)
        assert out.tolist() == expected.tolist()
        assert ctrl.saturated == ref.saturated
