"""The camera device: one interface, a simulated fast model, a rendered model, an OpenCV capture driver.

The camera rides on the platform and watches one AprilTag (tag36h11) fixed in the world (paper §3.1: "An
April-tag marker is used to locate the valve and also to measure any perturbation effecting the platform").
Every implementation returns a :class:`TagMeasurement`: the tag's pose in the camera frame and the platform
displacement derived from it, stamped with the frame's capture time.

Frames (rig conventions, docs/architecture.md): ``camera`` is a body frame, x forward along the optical
axis, y left, z up (ROS REP 103). The optical frame of the image (x right, y down, z forward) exists only
inside :mod:`rig.camera.frames`, where it is converted once.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from hil.frames import Pose
from rig.stewart.geometry import rows_to_rpy


class TagMeasurement(NamedTuple):
    """One detection of the world-fixed tag.

    A named tuple (immutable, fields by name), as the F/T's samples: the fast camera makes one per frame,
    and a frozen dataclass's ``__init__`` (``object.__setattr__`` per field) cost ~3x as much.

    t_capture_ns: when the frame was exposed (the time the pose is true at; the Kalman filter's update time).
    t_available_ns: when the measurement can be used (capture + camera latency + detection); the consumer
        must not use it earlier.
    tag_in_camera: the pose of the ``tag`` frame in the ``camera`` frame (camera -> tag).
    displacement: the platform's displacement from its nominal pose, nominal_platform -> platform.
    """

    t_capture_ns: int
    t_available_ns: int
    tag_id: int
    tag_in_camera: Pose
    displacement: Pose

    def displacement_vector(self) -> np.ndarray:
        """The displacement as 6 numbers: position (m, nominal platform axes) then roll, pitch, yaw (rad;
        hil.frames.Pose.rpy's convention, in the closed form of rig.stewart.geometry: scipy's Rotation
        costs ~100 us a call, at the camera's 30 Hz)."""
        rpy = rows_to_rpy(self.displacement.rotation.ravel().tolist())
        return np.array([*self.displacement.position.tolist(), *rpy])


@runtime_checkable
class Camera(Protocol):
    """A camera that measures the world-fixed tag: simulated (fast, rendered) or real (OpenCV capture)."""

    rate_hz: float

    def capture(self, t_ns: int) -> TagMeasurement | None:
        """Expose (or grab) one frame at time ``t_ns`` and detect the tag; None if the tag is not seen."""
        ...

    def close(self) -> None:
        """Release the device."""
        ...


def check_rate_latency(rate_hz: float, latency_s: float) -> None:
    """The frame rate and latency every camera takes: ValueError naming the parameter if not a positive
    finite rate (Hz) and a finite latency >= 0 (s)."""
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise ValueError(f"rate_hz must be a positive finite number, got {rate_hz!r}")
    if not np.isfinite(latency_s) or latency_s < 0:
        raise ValueError(f"latency_s must be a finite number >= 0, got {latency_s!r}")
