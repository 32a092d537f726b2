"""Render a grey camera frame of the tag: cv2.aruco's tag36h11 image warped by the pinhole model.

The frame is drawn at ``supersample`` times the resolution and area-averaged down, so the tag's edges land
at sub-pixel positions (no aliasing); then blurred (defocus, Gaussian) and given Gaussian read noise.
The background is a uniform mid grey.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from hil.frames import Pose
from rig import vec3
from rig.camera.frames import CameraIntrinsics, TagSpec, texture_in_optical

#: Texels per tag cell in the master texture (the warp samples it with bilinear interpolation).
TEXELS_PER_CELL = 16


@lru_cache(maxsize=8)
def tag_texture(tag_id: int, texels_per_cell: int = TEXELS_PER_CELL) -> np.ndarray:
    """The printed tag36h11 image, white border included: (10 c) x (10 c) uint8, c texels per cell."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    cells = cv2.aruco.generateImageMarker(dictionary, tag_id, 8)  # 8 x 8 cells: 6 x 6 code + black border
    printed = np.full((10, 10), 255, np.uint8)
    printed[1:9, 1:9] = cells
    texture = cv2.resize(printed, (10 * texels_per_cell,) * 2, interpolation=cv2.INTER_NEAREST)
    texture.setflags(write=False)
    return texture


def texel_to_plane(
    tag_size: float, first_texel: int = 0, texels_per_cell: int = TEXELS_PER_CELL
) -> np.ndarray:
    """3x3 map of texel coordinates (u, v, 1) of :func:`tag_texture`, cropped to start at ``first_texel``, to
    the printed tag's plane (x, y, 1) in metres from the tag centre (the texture frame).

    Texel i has its centre at (i + 0.5) / c cells from the printed edge; the tag centre is 5 cells in, and a
    cell is tag_size / 8 (the size is the black square's side, 8 cells).
    """
    cell = tag_size / 8.0
    c = texels_per_cell
    offset = ((first_texel + 0.5) / c - 5.0) * cell
    return np.array([[cell / c, 0.0, offset], [0.0, cell / c, offset], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class RenderSettings:
    """Image degradations. blur_sigma_px: Gaussian defocus (0: none); noise_std: read noise in grey levels."""

    supersample: int = 2
    blur_sigma_px: float = 0.8
    noise_std: float = 2.0
    background: int = 128

    def __post_init__(self) -> None:
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample!r}")
        if not np.isfinite(self.blur_sigma_px) or self.blur_sigma_px < 0:
            raise ValueError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px!r}")
        if not np.isfinite(self.noise_std) or self.noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std!r}")
        if not 0 <= self.background <= 255:
            raise ValueError(f"background must be a grey level 0..255, got {self.background!r}")


@dataclass
class TagRenderer:
    """Draws what the camera sees of the tag for a true camera -> tag pose."""

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    tag: TagSpec = field(default_factory=TagSpec)
    settings: RenderSettings = field(default_factory=RenderSettings)
    seed: int | None = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        # visible_floats's constants (intrinsics, tag, the outline's corners, fx fy cx cy, the last pixel
        # column and row), made again if either is rebound
        self._view: tuple | None = None

    def homography(self, tag_in_camera: Pose) -> np.ndarray:
        """Texel coordinates -> pixel coordinates of the supersampled frame (3x3)."""
        s = self.settings.supersample
        k = self.intrinsics
        # Pixel j of the frame covers supersampled pixels s j .. s j + s - 1, centred at (i + 0.5) / s - 0.5.
        K = np.array(
            [
                [s * k.fx, 0.0, s * (k.cx + 0.5) - 0.5],
                [0.0, s * k.fy, s * (k.cy + 0.5) - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        pose = texture_in_optical(tag_in_camera)
        R, t = pose.rotation, pose.position
        return K @ np.column_stack([R[:, 0], R[:, 1], t]) @ texel_to_plane(self.tag.size)

    def visible(self, tag_in_camera: Pose, margin_px: float = 2.0) -> bool:
        """True if the whole printed tag (white border included) is in front of and inside the image."""
        p = vec3.vec(tag_in_camera.position)
        return self.visible_floats(p, vec3.mat(tag_in_camera.rotation), margin_px)

    def visible_floats(self, p: vec3.V3, R: vec3.M3, margin_px: float = 2.0) -> bool:
        """:meth:`visible` of camera -> tag (p, R) as floats (3-tuple, row-major 9-tuple)."""
        k, tag = self.intrinsics, self.tag
        view = self._view
        if view is None or view[0] is not k or view[1] is not tag:  # both frozen: rebound, never changed
            h = 0.5 * tag.size * 10.0 / 8.0  # TagSpec.outline's corners (+-h, +-h, 0)
            corners = ((-h, -h), (h, -h), (h, h), (-h, h))
            view = self._view = (k, tag, corners, k.fx, k.fy, k.cx, k.cy, k.width - 1, k.height - 1)
        _, _, corners, fx, fy, px, py, last_u, last_v = view
        low_u, low_v = margin_px, margin_px
        high_u, high_v = last_u - margin_px, last_v - margin_px
        R0, R1, _, R3, R4, _, R6, R7, _ = R
        p0, p1, p2 = p
        for cx, cy in corners:
            # The corner in the optical frame, (-y, -z, x) of the camera frame (R_CAMERA_OPTICAL): a signed
            # permutation, so the negations are exact and these are the numbers of R_oc (R c + p).
            x = -(R3 * cx + R4 * cy + p1)
            y = -(R6 * cx + R7 * cy + p2)
            z = R0 * cx + R1 * cy + p0
            if not z > 0.05:
                return False
            u, v = fx * x / z + px, fy * y / z + py
            if not (low_u <= u <= high_u and low_v <= v <= high_v):
                return False
        return True

    def render(self, tag_in_camera: Pose) -> np.ndarray:
        """The grey frame (height x width, uint8)."""
        st = self.settings
        s = st.supersample
        w, h = self.intrinsics.width, self.intrinsics.height
        big = cv2.warpPerspective(
            tag_texture(self.tag.tag_id),
            self.homography(tag_in_camera),
            (w * s, h * s),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=st.background,
        )
        frame = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA) if s > 1 else big
        image = frame.astype(np.float32)
        if st.blur_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), st.blur_sigma_px)
        if st.noise_std > 0:
            image += self._rng.normal(0.0, st.noise_std, image.shape).astype(np.float32)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)
