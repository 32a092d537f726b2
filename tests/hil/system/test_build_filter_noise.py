"""The scenario runner's base-motion filter: its process noise is matched to the scenario's declared
disturbance (hil.system.build.base_motion_process_noise), checked on the whole camera chain."""

import numpy as np
import pytest

from hil.estimation.kalman import BaseMotionFilter, BaseMotionFilterParams
from hil.frames import Pose
from hil.planning.tasks import TASK_POINT
from hil.scenario.loader import load_scenario
from hil.system.build import base_motion_process_noise, task_side_camera_rig
from rig.camera import FastCamera
from rig.camera.frames import displacement_in_frame
from rig.world import DEFAULT_ARM_MOUNT, NOMINAL_PLATFORM_POSE
from tests.camera_filter import filtered_ticks


def stabilised(point: np.ndarray, platform_displacement: np.ndarray) -> np.ndarray:
    """A world-fixed point given in the nominal arm_base frame, seen from the displaced arm_base (the
    controller's base-stabilised reference, hil.control.reset: R^T (p - d))."""
    d = displacement_in_frame(platform_displacement, DEFAULT_ARM_MOUNT)
    return Pose.from_rpy(d[:3], d[3:]).inverse().apply(point)


def chain_rms(q: float, seconds: float = 12.0, seed: int = 11) -> float:
    """RMS (3-D norm, mm) of the stabilised contact point's error at the 125 Hz ticks after 2 s, estimate
    against truth: the runner's fast camera (30 Hz, 50 ms, its noise model on the task-side rig) watching
    the platform moved by T3's declared disturbance, the filter with the camera's R and process noise q."""
    scenario = load_scenario("valve-uvms-disturbed")
    disturbance = scenario.disturbance

    def truth(t_ns: int) -> Pose:
        return NOMINAL_PLATFORM_POSE @ Pose(disturbance.offset(t_ns * 1e-9))

    camera = FastCamera(truth, task_side_camera_rig(), seed=seed)
    kf = BaseMotionFilter(
        BaseMotionFilterParams(accel_psd_linear=q, measurement_covariance=camera.measurement_covariance())
    )
    kf.reset(0, np.r_[disturbance.offset(0.0), 0.0, 0.0, 0.0])
    errors = []
    for t, estimate, _ in filtered_ticks(camera, kf, seconds, first_frame=1):
        if t >= 2_000_000_000:
            true_displacement = np.r_[disturbance.offset(t * 1e-9), 0.0, 0.0, 0.0]
            estimated = stabilised(TASK_POINT, estimate.position)
            errors.append(estimated - stabilised(TASK_POINT, true_displacement))
    return float(1e3 * np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))


def test_runner_q_is_matched_to_t3_disturbance():
    # The q the runner builds for T3 (the closed form's optimum for the declared disturbance and the
    # camera's marginal sigma, hil.estimation.tuning: 2.04e-3) must beat, at the contact point through the
    # real camera noise (full R, correlated) and filter, a q ten times larger (the hand-tuned 0.02 it
    # replaced) and one ten times smaller. Measured with this chain (12 s, seeds 11, 5, 1): 0.96 / 0.91 / 0.94
    # mm RMS at q, 1.21 / 1.18 / 1.22 mm at 10 q, 1.20 / 1.18 / 1.19 mm at q / 10 (a 10 % margin kept).
    scenario = load_scenario("valve-uvms-disturbed")
    R = FastCamera(lambda t: NOMINAL_PLATFORM_POSE, task_side_camera_rig()).measurement_covariance()
    q = base_motion_process_noise(scenario, R)
    assert q == pytest.approx(2.04e-3, rel=0.02)
    matched, larger, smaller = chain_rms(q), chain_rms(10 * q), chain_rms(q / 10)
    assert matched < 0.9 * larger and matched < 0.9 * smaller, (matched, larger, smaller)
