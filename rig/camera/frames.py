"""Camera model, tag geometry and the frame conversions of the camera boundary (done once, here).

Three conventions meet at this boundary and are converted only here:

- the image's optical frame (OpenCV pinhole): x right, y down, z forward; pixel centres at integer
  coordinates, (0, 0) the centre of the top-left pixel;
- the AprilTag detector's tag frame (pupil-apriltags ``pose_R``/``pose_t``, checked against rendered
  images): x to the left and y up of the printed image as seen from the front, z into the tag; its
  pixel coordinates put pixel centres at half-integers (one half pixel off OpenCV's);
- the rig's frames: ``camera`` x forward, y left, z up; ``tag`` origin at the tag centre, z out of the
  printed face (towards the camera), x to the right and y up of the printed image.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from rig import vec3

#: Rotation camera <- optical (columns: the optical x, y, z axes in camera axes). ROS REP 103 / REP 105.
R_CAMERA_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: Rotation detector_tag <- tag: a half turn about the shared y axis (x and z flip).
R_DETECTOR_TAG = np.diag([-1.0, 1.0, -1.0])
#: Rotation tag <- texture, the frame of the printed image (x right, y down, z into the tag).
R_TAG_TEXTURE = np.diag([1.0, -1.0, -1.0])
#: Rotation detector_tag <- texture, diag(-1, -1, 1): the printed image turned half a turn about its normal.
R_DETECTOR_TEXTURE = R_DETECTOR_TAG @ R_TAG_TEXTURE
#: The detector's pixel coordinates minus OpenCV's (pixel centres at +0.5).
DETECTOR_PIXEL_OFFSET = 0.5


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics, no lens distortion (the simulated camera is ideal; a real one is rectified first).

    The default is close to an Intel RealSense D455 colour stream at 640x480 (the paper's camera, §3.1):
    about 80 deg horizontal field of view. cx, cy put the principal point at the image centre.
    """

    width: int = 640
    height: int = 480
    fx: float = 385.0
    fy: float = 385.0
    cx: float = 319.5
    cy: float = 239.5

    def __post_init__(self) -> None:
        for name in ("width", "height", "fx", "fy"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (0 <= self.cx < self.width and 0 <= self.cy < self.height):
            raise ValueError(f"principal point (cx, cy) = ({self.cx}, {self.cy}) must lie inside the image")

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K (OpenCV convention)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def detector_params(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in the AprilTag detector's pixel convention."""
        return (self.fx, self.fy, self.cx + DETECTOR_PIXEL_OFFSET, self.cy + DETECTOR_PIXEL_OFFSET)

    def project(self, points_optical: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of points (N, 3) given in the optical frame."""
        p = np.atleast_2d(points_optical)
        return np.column_stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy])


@dataclass(frozen=True)
class TagSpec:
    """The printed tag: family, id, and the side of its black square (the detector's tag_size), in m.

    A tag36h11 code is 8 x 8 cells inside its black border's outer edge, printed with one more cell of white
    around it (10 x 10 cells in all).
    """

    family: str = "tag36h11"
    tag_id: int = 0
    size: float = 0.20

    def __post_init__(self) -> None:
        if self.family != "tag36h11":
            raise ValueError(f"family must be 'tag36h11', got {self.family!r}")
        if not (0 <= self.tag_id < 587):
            raise ValueError(f"tag_id must be in 0..586 for tag36h11, got {self.tag_id!r}")
        if not np.isfinite(self.size) or self.size <= 0:
            raise ValueError(f"size must be a positive finite length in m, got {self.size!r}")

    def outline(self) -> np.ndarray:
        """The 4 corners (4, 3) of the printed white border, in the tag frame."""
        h = 0.5 * self.size * 10.0 / 8.0
        return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def _default_tag_in_world() -> Pose:
    # The tag faces the camera at the nominal pose: its z axis points along -x of the world, its image
    # x axis (the camera's right) along -y, its image y axis up (+z).
    rotation = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return Pose(np.array([0.80, 0.0, 1.296]), rotation)


@dataclass(frozen=True)
class CameraRig:
    """Where the camera and the tag are.

    platform_nominal: world -> platform at the nominal pose (paper §3.2: 1.196 m above and parallel to the
        ground); the displacement is measured from it.
    camera_in_platform: platform -> camera (the camera is mounted on the platform).
    tag_in_world: world -> tag (fixed). Default: 0.6 m in front of the camera at the nominal pose.
    """

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    tag: TagSpec = field(default_factory=TagSpec)
    platform_nominal: Pose = field(default_factory=lambda: Pose(np.array([0.0, 0.0, 1.196])))
    camera_in_platform: Pose = field(default_factory=lambda: Pose(np.array([0.20, 0.0, 0.10])))
    tag_in_world: Pose = field(default_factory=_default_tag_in_world)

    def __post_init__(self) -> None:
        # the fixed poses as floats (rig.vec3): the fast camera converts one pose per frame
        for name in ("platform_nominal", "camera_in_platform", "tag_in_world"):
            pose = getattr(self, name)
            object.__setattr__(self, f"_{name}", (vec3.vec(pose.position), vec3.mat(pose.rotation)))

    def tag_in_camera(self, platform_in_world: Pose) -> Pose:
        """camera -> tag for a platform pose (the truth the simulated cameras measure)."""
        p = vec3.vec(platform_in_world.position)
        return vec3.pose(*self.tag_in_camera_floats(p, vec3.mat(platform_in_world.rotation)))

    def tag_in_camera_floats(self, p: vec3.V3, R: vec3.M3) -> tuple[vec3.V3, vec3.M3]:
        """:meth:`tag_in_camera` of world -> platform (p, R) as floats (3-tuple, row-major 9-tuple)."""
        p_c, R_c = self._camera_in_platform  # type: ignore[attr-defined]
        p_t, R_t = self._tag_in_world  # type: ignore[attr-defined]
        R_cw = vec3.mm(R, R_c)  # world -> camera = (world -> platform) (platform -> camera)
        p_cw = vec3.add(vec3.mv(R, p_c), p)
        R_cwt = _transposed(R_cw)
        return vec3.mv(R_cwt, vec3.sub(p_t, p_cw)), vec3.mm(R_cwt, R_t)

    def platform_displacement(self, tag_in_camera: Pose) -> Pose:
        """nominal_platform -> platform from a measured camera -> tag pose.

        world -> platform = (world -> tag) (tag -> camera) (camera -> platform); the displacement is that
        pose seen from the nominal platform pose.
        """
        p = vec3.vec(tag_in_camera.position)
        return vec3.pose(*self.platform_displacement_floats(p, vec3.mat(tag_in_camera.rotation)))

    def platform_displacement_floats(self, p: vec3.V3, R: vec3.M3) -> tuple[vec3.V3, vec3.M3]:
        """:meth:`platform_displacement` of camera -> tag (p, R) as floats (3-tuple, row-major 9-tuple)."""
        p_c, R_c = self._camera_in_platform  # type: ignore[attr-defined]
        p_t, R_t = self._tag_in_world  # type: ignore[attr-defined]
        p_n, R_n = self._platform_nominal  # type: ignore[attr-defined]
        R_wc = vec3.mmt(R_t, R)  # world -> camera = (world -> tag) (tag -> camera)
        p_wc = vec3.sub(p_t, vec3.mv(R_wc, p))
        R_wp = vec3.mmt(R_wc, R_c)  # world -> platform = (world -> camera) (camera -> platform)
        p_wp = vec3.sub(p_wc, vec3.mv(R_wp, p_c))
        R_nt = _transposed(R_n)
        return vec3.mv(R_nt, vec3.sub(p_wp, p_n)), vec3.mm(R_nt, R_wp)


def _transposed(R: vec3.M3) -> vec3.M3:
    return (R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8])


def displacement_in_frame(displacement: np.ndarray, frame_in_platform: Pose) -> np.ndarray:
    """The displacement vector (xyz m, rpy rad) of a frame rigidly carried by the platform (e.g. arm_base).

    The platform moved by D (nominal_platform -> platform); a frame F fixed on it (platform -> F) moved by
    F^-1 D F, expressed in F's own nominal axes. This is the p_v the arm controller embeds (ArmInputs).
    """
    d = np.asarray(displacement, dtype=float).reshape(-1)
    if d.shape != (6,) or not np.all(np.isfinite(d)):
        raise ValueError(f"displacement must be 6 finite numbers (xyz, rpy), got {displacement!r}")
    moved = frame_in_platform.inverse() @ Pose.from_rpy(d[:3], d[3:]) @ frame_in_platform
    return np.concatenate([moved.position, moved.rpy()])


def displacement_covariance(
    rig: CameraRig, position_std: np.ndarray, rotation_std: np.ndarray, platform_in_world: Pose | None = None
) -> np.ndarray:
    """The 6x6 covariance of the displacement vector (xyz, rpy) for tag-pose noise, to first order.

    The tag pose noise is independent per axis of the camera frame: position_std (3, m) and rotation_std
    (3, rad, a rotation vector left-multiplying the true rotation). The displacement couples them: a tag
    orientation error of dtheta moves the inferred platform by about distance x dtheta, so the covariance
    is full, not diagonal. Evaluated at ``platform_in_world`` (default: the nominal pose) by central
    differences of :meth:`CameraRig.platform_displacement`; this is the Kalman filter's R.
    """
    sigma = np.r_[np.broadcast_to(position_std, 3), np.broadcast_to(rotation_std, 3)].astype(float)
    if np.any(~np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(f"position_std and rotation_std must be finite and >= 0, got {sigma!r}")
    truth = rig.tag_in_camera(platform_in_world if platform_in_world is not None else rig.platform_nominal)

    def displacement(delta: np.ndarray) -> np.ndarray:
        measured = Pose(
            truth.position + delta[:3], Rotation.from_rotvec(delta[3:]).as_matrix() @ truth.rotation
        )
        d = rig.platform_displacement(measured)
        return np.r_[d.position, d.rpy()]

    h = 1e-6
    J = np.column_stack([(displacement(h * e) - displacement(-h * e)) / (2 * h) for e in np.eye(6)])
    return J @ np.diag(sigma**2) @ J.T


def optical_from_camera(pose_in_camera: Pose) -> Pose:
    """A pose given in the rig's camera frame, re-expressed in the optical frame."""
    to_optical = Pose(np.zeros(3), R_CAMERA_OPTICAL.T)
    return to_optical @ pose_in_camera


def tag_in_camera_from_detector(R_optical_detector: np.ndarray, t_optical: np.ndarray) -> Pose:
    """The detector's (pose_R, pose_t) of its tag frame in the optical frame -> camera -> tag (rig frames)."""
    rotation = R_CAMERA_OPTICAL @ np.asarray(R_optical_detector, dtype=float) @ R_DETECTOR_TAG
    position = R_CAMERA_OPTICAL @ np.asarray(t_optical, dtype=float).reshape(3)
    return Pose(position, rotation)


def texture_in_optical(tag_in_camera: Pose) -> Pose:
    """optical -> texture (printed image frame) for a camera -> tag pose: what the renderer projects."""
    return optical_from_camera(tag_in_camera) @ Pose(np.zeros(3), R_TAG_TEXTURE)
