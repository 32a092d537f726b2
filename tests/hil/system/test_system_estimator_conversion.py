"""The estimator's arm_base conversion (EstimatorComponent._in_arm_base, written out on floats) against the
composition of rig.vec3's products and rig.stewart.geometry's rpy conversions it spells out, to the bit,
and against rig.camera.frames.displacement_in_frame (scipy's rpy) at gimbal lock."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hil.estimation.kalman import BaseMotionFilter
from hil.frames import Pose
from hil.system.components import EstimatorComponent
from rig import vec3
from rig.camera.frames import displacement_in_frame
from rig.stewart.geometry import rows_to_rpy, rpy_to_rows
from rig.world import DEFAULT_ARM_MOUNT


def _by_vec3(d: list[float], mount: Pose) -> list[float]:
    """F^-1 D F with rig.vec3's mm / mv / add / sub (the conversion before it was written out)."""
    R_f, p_f, R_ft = vec3.mat(mount.rotation), vec3.vec(mount.position), vec3.mat(mount.rotation.T)
    x, y, z, roll, pitch, yaw = d
    R_d = rpy_to_rows(roll, pitch, yaw)
    R = vec3.mm(R_ft, vec3.mm(R_d, R_f))
    p = vec3.mv(R_ft, vec3.sub(vec3.add(vec3.mv(R_d, p_f), (x, y, z)), p_f))
    return [*p, *rows_to_rpy(R)]


def test_conversion_equals_the_vec3_composition_to_the_bit_for_random_mounts():
    # the runner's mount and random ones (any rotation, an offset), random displacements, among them exact
    # zeros (the filter's state before its first frame) and pitches at +-pi/2 (gimbal lock's branch)
    rng = np.random.default_rng(8)
    mounts = [DEFAULT_ARM_MOUNT] + [
        Pose(rng.normal(0.0, 0.1, 3), Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix())
        for _ in range(5)
    ]
    for mount in mounts:
        component = EstimatorComponent(BaseMotionFilter(), 125.0, mount)
        cases = [
            [0.0] * 6,
            [0.01, -0.02, 0.0, 0.0, math.pi / 2, 0.3],
            [0.0, 0.0, 0.01, 0.2, -math.pi / 2, -0.1],
        ]
        cases += [np.r_[rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.4, 0.4, 3)].tolist() for _ in range(100)]
        for d in cases:
            out = component._in_arm_base(d)
            assert isinstance(out, np.ndarray) and out.shape == (6,)
            assert out.tolist() == _by_vec3(d, mount)


@pytest.mark.filterwarnings("ignore:Gimbal lock detected")  # scipy's, in displacement_in_frame's rpy
def test_conversion_at_gimbal_lock_is_the_rotation_s_own():
    # at pitch +-pi/2 of the runner's mount (a yaw of pi) the converted rotation is the same rotation as
    # displacement_in_frame's (scipy's rpy splits roll and yaw differently there): compare the matrices
    component = EstimatorComponent(BaseMotionFilter(), 125.0, DEFAULT_ARM_MOUNT)
    for d in ([0.01, -0.02, 0.03, 0.3, math.pi / 2, -0.2], [0.0, 0.0, 0.0, -0.1, -math.pi / 2, 0.4]):
        out = component._in_arm_base(d)
        expected = displacement_in_frame(np.array(d), DEFAULT_ARM_MOUNT)
        np.testing.assert_allclose(out[:3], expected[:3], atol=1e-15)
        np.testing.assert_allclose(
            Pose.from_rpy(out[:3], out[3:]).rotation,
            Pose.from_rpy(expected[:3], expected[3:]).rotation,
            atol=1e-15,
        )
