"""OmniGroundVehicle against hand-computed mechanics: Coulomb stopping, stiction, viscous terminal speeds,
the wall contact, eq. (14) on the base, and the setpoint controller on the planner's quartic path."""

import math

import numpy as np
import pytest

from hil.frames import Pose
from hil.planning.spline import QuarticSplinePath
from vehicle_models.base import VehicleInputs, VehicleModel
from vehicle_models.ground import (
    OmniGroundParams,
    OmniGroundVehicle,
    Wall,
    allocation_matrix,
    omni_wheel_layout,
)

DT = 1 / 33
G = 9.81


def coast(vehicle: OmniGroundVehicle, seconds: float, inputs: VehicleInputs | None = None) -> None:
    for _ in range(round(seconds / DT)):
        vehicle.step(DT, inputs or VehicleInputs())


def test_is_a_vehicle_model():
    # VehicleModel's methods on a frictionless vehicle with no controller: reset holds it at the pose, at
    # rest; step with a constant world force F for 1 s gives v = F t / m and x = F t^2 / (2 m) (by hand,
    # F = 8 N, m = 80 kg: 0.1 m/s, 5 cm), along world x whatever the heading, the heading unchanged.
    params = OmniGroundParams(mu_coulomb=0.0, viscous_n_s_m=0.0, viscous_yaw_nm_s=0.0)
    vehicle = OmniGroundVehicle(params, controller=None)
    assert isinstance(vehicle, VehicleModel) and vehicle.rate_hz == 33.0
    start = Pose.from_rpy(np.array([1.0, 2.0, 0.0]), [0, 0, 0.7])
    vehicle.reset(start)
    state = vehicle.step(DT, VehicleInputs())
    np.testing.assert_array_equal(state.pose.position, start.position)
    assert not np.any(state.twist)
    vehicle.reset(start)
    push = VehicleInputs(disturbance=np.array([8.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    for _ in range(33):
        state = vehicle.step(DT, push)
    assert state.twist[0] == pytest.approx(0.1, rel=1e-9) and state.twist[1] == pytest.approx(0.0, abs=1e-12)
    # semi-implicit Euler at 1 ms: x runs ahead by a h t / 2 = 5e-5 m
    assert state.pose.position[0] - 1.0 == pytest.approx(0.05, abs=6e-5)
    assert state.pose.position[1] == pytest.approx(2.0, abs=1e-12)
    assert state.pose.rpy()[2] == pytest.approx(0.7, abs=1e-12)


@pytest.mark.parametrize("heading", [0.0, 0.7])
@pytest.mark.parametrize("n_wheels", [3, 4])
def test_stopping_distance_matches_coulomb_friction(heading: float, n_wheels: int):
    mu, v0 = 0.05, 0.5
    params = OmniGroundParams(mu_coulomb=mu, viscous_n_s_m=0.0, viscous_yaw_nm_s=0.0, n_wheels=n_wheels)
    vehicle = OmniGroundVehicle(params, controller=None)
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    vehicle.reset(Pose.from_rpy(np.zeros(3), [0, 0, heading]), twist=np.r_[v0 * direction, 0, 0, 0])
    coast(vehicle, 2.0)  # stops after v0 / (mu g) = 1.02 s
    expected = v0**2 / (2 * mu * G)  # constant deceleration mu g: 0.2548 m
    travelled = vehicle.state.pose.position
    # the semi-implicit Euler step of h = 1 ms shortens the distance by v0 h / 2 = 0.25 mm
    assert np.linalg.norm(travelled) == pytest.approx(expected, abs=0.5 * v0 * params.max_step_s + 1e-6)
    assert np.allclose(travelled[:2] / np.linalg.norm(travelled), direction[:2], atol=1e-9)
    assert np.allclose(vehicle.state.twist, 0.0, atol=1e-12)
    assert vehicle.state.pose.rpy()[2] == pytest.approx(heading, abs=1e-12)


def test_stopping_time_matches_coulomb_friction():
    mu, v0 = 0.1, 0.4
    vehicle = OmniGroundVehicle(OmniGroundParams(mu_coulomb=mu, viscous_n_s_m=0.0), controller=None)
    vehicle.reset(Pose(), twist=np.array([0.0, v0, 0, 0, 0, 0]))
    t_stop = v0 / (mu * G)  # 0.408 s
    vehicle.step(0.9 * t_stop, VehicleInputs())
    assert vehicle.state.twist[1] == pytest.approx(0.1 * v0, abs=1e-9)  # linear decay of the speed
    vehicle.step(0.2 * t_stop, VehicleInputs())
    assert abs(vehicle.state.twist[1]) < 1e-12  # stopped (and stays: friction never pushes it backwards)


def test_static_friction_holds_then_breaks_free():
    params = OmniGroundParams(mu_coulomb=0.05, viscous_n_s_m=0.0, wheel_force_limit_n=1000.0)
    friction = params.mu_coulomb * params.mass_kg * G  # 39.24 N
    vehicle = OmniGroundVehicle(params, controller=None)
    vehicle.reset(Pose())
    coast(vehicle, 1.0, VehicleInputs(control_wrench=np.array([0.9 * friction, 0, 0, 0, 0, 0])))
    assert np.allclose(vehicle.state.pose.position, 0.0, atol=1e-15)
    push = 1.5 * friction
    vehicle.step(1.0, VehicleInputs(control_wrench=np.array([push, 0, 0, 0, 0, 0])))
    accel = (push - friction) / params.mass_kg
    x = vehicle.state.pose.position[0]
    # x = a t^2 / 2 with the Euler step's extra a h t / 2
    assert x == pytest.approx(0.5 * accel * 1.0**2, abs=accel * params.max_step_s)
    assert vehicle.state.twist[0] == pytest.approx(accel * 1.0, rel=1e-9)


def test_collision_with_the_wall_stops_the_base():
    params = OmniGroundParams(viscous_n_s_m=0.0)
    wall = Wall(center=(0.6, 0.0), yaw=math.pi / 2, length=3.0, thickness=0.1)  # face at x = 0.55
    vehicle = OmniGroundVehicle(params, controller=None, obstacles=[wall])
    vehicle.reset(Pose(), twist=np.array([0.5, 0, 0, 0, 0, 0]))
    coast(vehicle, 1.5)
    # free, it would coast 0.2548 m (to x = 0.2548 + the front at 0.4 + 0.2548 > 0.55): the wall stops it
    # with its front face (x + L/2) at the wall face x = 0.55, within pymunk's collision slop of 0.1 mm
    front = vehicle.state.pose.position[0] + params.length_m / 2
    assert front == pytest.approx(0.55, abs=2e-4)
    assert np.allclose(vehicle.state.twist, 0.0, atol=1e-9)
    assert vehicle.in_contact


def test_controller_pushing_into_the_wall_stays_at_the_wall():
    wall = Wall(center=(1.0, 0.0), yaw=math.pi / 2, length=3.0, thickness=0.1)
    vehicle = OmniGroundVehicle(obstacles=[wall])
    vehicle.reset(Pose())
    coast(vehicle, 4.0, VehicleInputs(setpoint=Pose(np.array([2.0, 0.0, 0.0]))))
    assert vehicle.state.pose.position[0] + 0.4 == pytest.approx(0.95, abs=2e-4)
    assert abs(vehicle.state.twist[0]) < 1e-9
    assert vehicle.saturated  # the wheels push at their limit, the integrator is held


def test_follows_the_quartic_spline():
    start, goal = np.array([0.0, 0.0]), np.array([0.12, -0.08])
    path = QuarticSplinePath(start, goal, speed_limit=0.1)  # D = 0.144 m, T = 2 D / v = 2.88 s
    vehicle = OmniGroundVehicle()
    vehicle.reset(Pose())
    worst = 0.0
    n = round(5.0 / DT)
    for k in range(1, n + 1):
        xy = path.position(k * DT)
        state = vehicle.step(DT, VehicleInputs(setpoint=Pose(np.r_[xy, 0.0])))
        worst = max(worst, float(np.linalg.norm(state.pose.position[:2] - path.position((k) * DT))))
    assert np.linalg.norm(vehicle.state.pose.position[:2] - goal) < 2e-3
    assert worst < 0.02  # tracking error along the way (peak speed 0.1 m/s)
    assert abs(vehicle.state.pose.rpy()[2]) < 1e-3


def test_arm_reaction_turns_the_base_by_eq_14():
    # No Coulomb friction: the wrench ends at viscous terminal speeds v = f / c, w = tau / c_yaw.
    params = OmniGroundParams(mu_coulomb=0.0, viscous_n_s_m=80.0, viscous_yaw_nm_s=8.0)
    mount = Pose(np.array([0.3, 0.0, 0.5]))  # arm base 0.3 m ahead of the centre, 0.5 m up
    vehicle = OmniGroundVehicle(params, controller=None, arm_mount=mount)
    vehicle.reset(Pose())
    f_b = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])  # 2 N sideways at the arm base
    vehicle.step(10.0, VehicleInputs(arm_wrench=f_b))  # 10 s >> m / c = 1 s, I / c_yaw = 0.83 s
    # eq. (14) by hand: tau_z = r_x f_y - r_y f_x = 0.3 * 2 = 0.6 N m; the force rotates with the base, so
    # check the turn rate and the speed, which do not depend on the heading
    assert vehicle.state.twist[5] == pytest.approx(0.6 / 8.0, rel=1e-3)
    assert np.linalg.norm(vehicle.state.twist[:2]) == pytest.approx(2.0 / 80.0, rel=2e-2)


def test_world_disturbance_moves_the_base():
    params = OmniGroundParams(mu_coulomb=0.0, viscous_n_s_m=80.0)
    vehicle = OmniGroundVehicle(params, controller=None)
    vehicle.reset(Pose.from_rpy(np.zeros(3), [0, 0, 1.0]))
    vehicle.step(10.0, VehicleInputs(disturbance=np.array([3.0, -1.0, 50.0, 9.0, 9.0, 0.0])))
    # world-axes force, terminal speed f / c (time constant m / c = 1 s, 10 s: within e^-10)
    assert np.allclose(vehicle.state.twist[:3], [3.0 / 80, -1.0 / 80, 0.0], rtol=1e-4, atol=1e-12)
    assert vehicle.state.pose.position[2] == 0.0  # z stays fixed; the floor takes f_z and roll/pitch moments


def test_allocation_is_invertible_and_saturation_keeps_direction():
    for n in (3, 4):
        r, d = omni_wheel_layout(n, 0.35)
        A = allocation_matrix(r, d)
        assert A.shape == (3, n)
        assert np.allclose(A @ np.linalg.pinv(A), np.eye(3))
        assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    params = OmniGroundParams(wheel_force_limit_n=10.0, mu_coulomb=0.0, viscous_n_s_m=0.0)
    vehicle = OmniGroundVehicle(params, controller=None)
    vehicle.reset(Pose())
    wish = np.array([300.0, 100.0, 0.0, 0.0, 0.0, 0.0])
    vehicle.step(0.01, VehicleInputs(control_wrench=wish))
    assert vehicle.saturated
    assert np.max(np.abs(vehicle.wheel_forces)) == pytest.approx(10.0)
    applied = vehicle.allocation @ vehicle.wheel_forces
    # same direction, scaled down
    assert applied[0] * wish[1] - applied[1] * wish[0] == pytest.approx(0.0, abs=1e-9)
    velocity = vehicle.state.twist[:2]
    assert np.allclose(velocity, applied[:2] / params.mass_kg * 0.01, rtol=1e-9)


def test_bad_parameters_and_inputs():
    with pytest.raises(ValueError, match="n_wheels"):
        OmniGroundParams(n_wheels=5)
    with pytest.raises(ValueError, match="mass_kg"):
        OmniGroundParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match="mu_coulomb"):
        OmniGroundParams(mu_coulomb=float("nan"))
    vehicle = OmniGroundVehicle()
    with pytest.raises(ValueError, match="level"):
        vehicle.reset(Pose.from_rpy(np.zeros(3), [0.1, 0, 0]))
    vehicle.reset(Pose())
    with pytest.raises(ValueError, match="arm_wrench"):
        vehicle.step(DT, VehicleInputs(arm_wrench=np.array([np.nan, 0, 0, 0, 0, 0])))
    with pytest.raises(ValueError, match="setpoint"):
        vehicle.step(DT, VehicleInputs(setpoint=Pose(np.array([np.inf, 0, 0]))))
    with pytest.raises(ValueError, match="dt"):
        vehicle.step(0.0, VehicleInputs())
