"""A healthy tick of the safety supervisor's inputs, shared by its tests (tests/hil/safety)."""

import numpy as np

from rig.stewart.geometry import DEFAULT_GEOMETRY

HOME_LEGS = DEFAULT_GEOMETRY.home_leg_lengths()  # 0.3429 m each (docs/rig.md)


def nominal_tick(joint_speed: float = 0.0) -> dict:
    """Every signal well inside its limit (joints mid-range, home platform, small wrench); the joints and
    their command move at ``joint_speed`` rad/s each."""
    return {
        "wrench": np.array([0.5, -0.2, 1.5, 0.01, 0.02, 0.0]),
        "wrench_ft": np.array([1.0, 2.0, 3.0, 0.1, 0.1, 0.1]),
        "q": np.array([0.0, -1.57, 1.2, -1.2, -1.57, 0.0]),
        "qd": np.full(6, joint_speed),
        "tau": np.array([0.0, -10.0, 5.0, 1.0, 0.1, 0.0]),
        "q_cmd": np.array([0.0, -1.57, 1.2, -1.2, -1.57, 0.0]),
        "qd_cmd": np.full(6, joint_speed),
        "tcp_speed": 0.05,
        "base_motion": np.zeros(6),
        "platform_pose": DEFAULT_GEOMETRY.home_pose(),
        "platform_legs": HOME_LEGS.copy(),
        "platform_legs_cmd": HOME_LEGS.copy(),
        "vehicle_position": np.zeros(3),
        "controller_fault": None,
        "fmu_error": None,
        "vehicle_fault": None,
    }


def with_value(signals: dict, name: str, index: int | None, value: object) -> dict:
    """``signals`` with signal ``name`` replaced by ``value`` (``index`` None), or with its entry ``index``
    set to ``value`` in a copy of its array (the original's arrays are left as they are)."""
    s = dict(signals)
    if index is None:
        s[name] = value
    else:
        s[name] = s[name].copy()
        s[name][index] = value
    return s
