"""The arm's reaction on the vehicle: paper eq. (14)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hil import frames
from hil.frames import Pose

Vec = NDArray[np.float64]


def wrench_transform(base_in_vehicle: Pose) -> Vec:
    """Paper eq. (14): the 6x6 map of f_b to tau_d, [[vRb, 0], [[r_b]x vRb, vRb]]: tau_d = X f_b.

    base_in_vehicle: the arm_base pose in the vehicle frame (rotation vRb, position r_b of its origin).
    f_b is the wrench [f; tau] the arm applies on its base, in arm_base axes at the arm_base origin; tau_d
    is the same wrench on the vehicle, in vehicle axes about the vehicle origin. The vehicle models build it
    once from their mount and apply it each step. The matrix is the frame algebra's wrench transform
    (hil.frames.wrench_transform), named here for eq. (14).
    """
    return frames.wrench_transform(base_in_vehicle.rotation, base_in_vehicle.position)
