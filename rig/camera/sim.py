"""Simulated cameras: *fast* (true pose + noise + latency) and *rendered* (image -> AprilTag detector).

Both read the truth from a callable ``platform_pose(t_ns) -> Pose`` (world -> platform at time t_ns),
which the simulated world provides, and stamp the measurement with the capture time and the time it
becomes available (capture + ``latency_s``). :class:`MeasurementDelayLine` hands measurements over when
they are due, for a simulated-time loop.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.frames import Pose
from rig import vec3
from rig.camera.detect import DetectorSettings, TagDetection, TagPoseDetector
from rig.camera.frames import CameraRig, displacement_covariance
from rig.camera.interface import TagMeasurement, check_rate_latency
from rig.camera.render import RenderSettings, TagRenderer

PlatformTruth = Callable[[int], Pose]

#: Default frame rate (Hz) and latency (s): a 30 Hz colour stream; capture-to-host latency of a USB
#: RealSense-class camera is a few frame periods (our assumption, stated in docs/sensing.md).
DEFAULT_RATE_HZ = 30.0
DEFAULT_LATENCY_S = 0.050
#: Frames whose noise is drawn at once: the generator fills a block in order, so the numbers are those of
#: the two draws of 3 per frame (rotation, then position), at a fraction of numpy's per-call cost.
NOISE_BLOCK_FRAMES = 128


def measurement_from_detection(
    rig: CameraRig, detection: TagDetection, t_capture_ns: int, t_available_ns: int
) -> TagMeasurement:
    """Stamp a detection and derive the platform displacement from it."""
    return TagMeasurement(
        t_capture_ns=int(t_capture_ns),
        t_available_ns=int(t_available_ns),
        tag_id=detection.tag_id,
        tag_in_camera=detection.tag_in_camera,
        displacement=rig.platform_displacement(detection.tag_in_camera),
    )


def detect_measurement(
    detector: TagPoseDetector, rig: CameraRig, image: np.ndarray, t_capture_ns: int, latency_s: float
) -> TagMeasurement | None:
    """Detect the tag in a frame captured at ``t_capture_ns`` and stamp it available ``latency_s`` later;
    None if the tag is not found (the ``detect`` of every image-based camera)."""
    detection = detector.detect(image)
    if detection is None:
        return None
    return measurement_from_detection(rig, detection, t_capture_ns, t_capture_ns + round(latency_s * 1e9))


@dataclass
class FastCamera:
    """The true camera -> tag pose with Gaussian noise, delivered ``latency_s`` after capture.

    Noise is independent per axis of the camera frame (x along the optical axis): position_std in m and
    rotation_std in rad (a rotation vector left-multiplying the true rotation). The defaults are a real
    camera's order of magnitude at 0.6 m (calibration, lighting; docs/sensing.md) with the rendered
    camera's shape: depth is the noisiest position axis, tilt about the image axes the noisiest rotation
    (the idealised rendered image itself gives ~10x less). Returns None when the tag is out of view.
    """

    platform_pose: PlatformTruth
    rig: CameraRig = field(default_factory=CameraRig)
    rate_hz: float = DEFAULT_RATE_HZ
    latency_s: float = DEFAULT_LATENCY_S
    position_std: np.ndarray = field(default_factory=lambda: np.array([3.0e-4, 1.0e-4, 1.0e-4]))
    rotation_std: np.ndarray = field(default_factory=lambda: np.radians([0.02, 0.1, 0.1]))
    seed: int | None = 0

    def __post_init__(self) -> None:
        check_rate_latency(self.rate_hz, self.latency_s)
        for name in ("position_std", "rotation_std"):
            value = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), 3).copy()
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"{name} must be finite and >= 0 (scalar or 3), got {getattr(self, name)!r}")
            setattr(self, name, value)
        self._rng = np.random.default_rng(self.seed)
        # the noise of a frame is 0 + std * z (numpy's normal(0, std)) for the frame's 6 standard normals z:
        # rotation_std's three first, then position_std's, with the standard deviations of construction
        self._noise_std = np.concatenate([self.rotation_std, self.position_std])
        self._noise: list[list[list[float]]] = []  # frames' noise drawn ahead from _rng
        self._noise_at = 0
        self._latency_ns = round(self.latency_s * 1e9)
        self._fov = TagRenderer(self.rig.intrinsics, self.rig.tag)  # only its visibility test is used

    def capture(self, t_ns: int) -> TagMeasurement | None:
        """The noisy tag pose at ``t_ns``; None if the tag is not fully in view."""
        # on floats (rig.vec3: numpy's per-call cost on 3-vectors was most of a frame), Poses at the end
        platform = self.platform_pose(t_ns)
        rig = self.rig
        p, R = rig.tag_in_camera_floats(vec3.vec(platform.position), vec3.mat(platform.rotation))
        if not self._fov.visible_floats(p, R):
            return None
        turn, shift = self._frame_noise()
        R = vec3.mm(vec3.exp3(turn), R)  # the rotation vector's turn, left-multiplying the truth
        p = vec3.add(p, shift)
        displacement_p, displacement_R = rig.platform_displacement_floats(p, R)
        tag_in_camera, displacement = _poses(p, R, displacement_p, displacement_R)
        t_capture_ns = int(t_ns)
        return TagMeasurement(
            t_capture_ns=t_capture_ns,
            t_available_ns=t_capture_ns + self._latency_ns,
            tag_id=rig.tag.tag_id,
            tag_in_camera=tag_in_camera,
            displacement=displacement,
        )

    def _frame_noise(self) -> list[list[float]]:
        """The frame's noise (rotation vector, then position offset) from the generator's stream, drawn
        ahead in blocks: standard normals in the order of one draw of 6 per frame, 0 + std * z in numpy
        (IEEE products and sums, the numbers of Python's floats)."""
        at = self._noise_at
        if at == len(self._noise):
            normals = self._rng.standard_normal((NOISE_BLOCK_FRAMES, 6))
            noise = 0.0 + normals * self._noise_std
            self._noise, at = noise.reshape(NOISE_BLOCK_FRAMES, 2, 3).tolist(), 0  # [turn, shift] per frame
        self._noise_at = at + 1
        return self._noise[at]

    def measurement_covariance(self) -> np.ndarray:
        """The 6x6 covariance of this camera's displacement vector at the nominal pose (the KF's R)."""
        return displacement_covariance(self.rig, self.position_std, self.rotation_std)

    def close(self) -> None:
        """Nothing to release."""


def _poses(p: vec3.V3, R: vec3.M3, q: vec3.V3, Q: vec3.M3) -> tuple[Pose, Pose]:
    """The Poses (p, R) and (q, Q) of floats, their arrays views of one (rig.vec3.pose's, one array made)."""
    values = np.array((*p, *R, *q, *Q))
    return Pose(values[0:3], values[3:12].reshape(3, 3)), Pose(values[12:15], values[15:24].reshape(3, 3))


@dataclass
class RenderedCamera:
    """Renders the frame the camera would see (rig.camera.render) and runs the AprilTag detector on it.

    ``capture`` is synchronous (it costs the detection time, ~10 ms); in real-time mode put the
    :meth:`grab` / :meth:`detect` halves around an :class:`rig.camera.worker.AsyncTagDetector`.
    """

    platform_pose: PlatformTruth
    rig: CameraRig = field(default_factory=CameraRig)
    rate_hz: float = DEFAULT_RATE_HZ
    latency_s: float = DEFAULT_LATENCY_S
    render_settings: RenderSettings = field(default_factory=RenderSettings)
    detector_settings: DetectorSettings = field(default_factory=DetectorSettings)
    seed: int | None = 0

    def __post_init__(self) -> None:
        check_rate_latency(self.rate_hz, self.latency_s)
        self.renderer = TagRenderer(self.rig.intrinsics, self.rig.tag, self.render_settings, self.seed)
        self.detector = TagPoseDetector(self.rig.intrinsics, self.rig.tag, self.detector_settings)

    def grab(self, t_ns: int) -> np.ndarray:
        """The rendered grey frame exposed at ``t_ns``."""
        return self.renderer.render(self.rig.tag_in_camera(self.platform_pose(t_ns)))

    def detect(self, image: np.ndarray, t_capture_ns: int) -> TagMeasurement | None:
        """Detect the tag in a frame captured at ``t_capture_ns``; available ``latency_s`` later."""
        return detect_measurement(self.detector, self.rig, image, t_capture_ns, self.latency_s)

    def detect_pose(self, platform_pose: Pose, t_capture_ns: int) -> TagMeasurement | None:
        """Render the frame for a platform pose (world -> platform, sampled at the capture time) and detect
        the tag in it: the whole job for an :class:`rig.camera.worker.AsyncTagDetector` in real time."""
        return self.detect(self.renderer.render(self.rig.tag_in_camera(platform_pose)), t_capture_ns)

    def capture(self, t_ns: int) -> TagMeasurement | None:
        """Render and detect the frame at ``t_ns``."""
        return self.detect(self.grab(t_ns), t_ns)

    def close(self) -> None:
        """Nothing to release."""


class MeasurementDelayLine:
    """Holds measurements until their ``t_available_ns`` (a priority queue on that time)."""

    def __init__(self) -> None:
        self._queue: list[tuple[int, int, TagMeasurement]] = []
        self._count = 0

    def push(self, measurement: TagMeasurement | None) -> None:
        """Queue a measurement (None is ignored: a frame without the tag)."""
        if measurement is not None:
            heapq.heappush(self._queue, (measurement.t_available_ns, self._count, measurement))
            self._count += 1

    def pop_due(self, t_ns: int) -> list[TagMeasurement]:
        """All measurements available at or before ``t_ns``, in order of availability."""
        due = []
        while self._queue and self._queue[0][0] <= t_ns:
            due.append(heapq.heappop(self._queue)[2])
        return due

    def __len__(self) -> int:
        return len(self._queue)
