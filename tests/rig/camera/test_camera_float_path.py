"""The fast camera's frame on floats (rig/camera/sim.py FastCamera.capture, render.py visible_floats)
against references computed here: numpy's projection of the tag outline, and the frame's algebra step by
step from the seeded generator's own normal draws."""

import numpy as np
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from rig import vec3
from rig.camera.frames import R_CAMERA_OPTICAL, CameraIntrinsics, CameraRig
from rig.camera.render import TagRenderer
from rig.camera.sim import NOISE_BLOCK_FRAMES, FastCamera


def _visible_by_projection(
    renderer: TagRenderer, tag_in_camera: Pose, margin_px: float
) -> tuple[bool, float]:
    """The visibility test with numpy: the outline's corners to the optical frame (R_CAMERA_OPTICAL) and
    projected by CameraIntrinsics.project. Also how near the decision is to a threshold (px or m)."""
    corners = tag_in_camera.rotation @ renderer.tag.outline().T + tag_in_camera.position[:, None]
    optical = (R_CAMERA_OPTICAL.T @ corners).T
    k = renderer.intrinsics
    depth = optical[:, 2]
    if not np.all(depth > 0.05):
        return False, float(np.min(np.abs(depth - 0.05)))
    uv = k.project(optical)
    low = uv - margin_px
    high = np.array([k.width - 1 - margin_px, k.height - 1 - margin_px]) - uv
    nearest = float(min(np.min(np.abs(low)), np.min(np.abs(high)), np.min(np.abs(depth - 0.05))))
    return bool(np.all(low >= 0) and np.all(high >= 0)), nearest


def test_visibility_on_floats_is_the_projection_of_the_outline():
    # 3000 camera -> tag poses around the nominal one, half of them partly out of view or behind the
    # camera; decisions within 1e-9 of a threshold (where the two roundings may differ) are skipped. The
    # principal point is off centre and fx != fy, so that a mirrored or transposed image would show.
    rng = np.random.default_rng(2)
    rig = CameraRig(intrinsics=CameraIntrinsics(fx=385.0, fy=300.0, cx=250.0, cy=300.0))
    renderer = TagRenderer(rig.intrinsics, rig.tag)
    nominal = rig.tag_in_camera(rig.platform_nominal)
    seen = unseen = 0
    for _ in range(3000):
        turn = Rotation.from_rotvec(rng.normal(0.0, 0.6, 3)).as_matrix()
        pose = Pose(nominal.position + rng.normal(0.0, [0.5, 0.4, 0.3]), turn @ nominal.rotation)
        margin = float(rng.choice([0.0, 2.0, 10.0]))
        expected, nearest = _visible_by_projection(renderer, pose, margin)
        if nearest < 1e-9:
            continue
        assert renderer.visible(pose, margin) == expected
        seen, unseen = seen + expected, unseen + (not expected)
    assert seen > 300 and unseen > 300


def test_visibility_follows_a_rebound_intrinsics_or_tag():
    # visible_floats keeps the image and tag constants of its last call; rebinding the renderer's
    # intrinsics (a narrower image) or tag (a larger one) must be seen: the same poses, decided against
    # the numpy projection with the new ones.
    rng = np.random.default_rng(5)
    rig = CameraRig()
    renderer = TagRenderer(rig.intrinsics, rig.tag)
    nominal = rig.tag_in_camera(rig.platform_nominal)
    poses = [Pose(nominal.position + rng.normal(0.0, [0.2, 0.15, 0.1]), nominal.rotation) for _ in range(400)]
    changed = 0
    for rebind in (
        lambda r: setattr(r, "intrinsics", CameraIntrinsics(width=320, height=240, cx=160.0, cy=120.0)),
        lambda r: setattr(r, "tag", type(r.tag)(tag_id=r.tag.tag_id, size=3.0 * r.tag.size)),
    ):
        before = [renderer.visible(pose, 2.0) for pose in poses]
        rebind(renderer)
        for pose, was in zip(poses, before, strict=True):
            expected, nearest = _visible_by_projection(renderer, pose, 2.0)
            if nearest < 1e-9:
                continue
            assert renderer.visible(pose, 2.0) == expected
            changed += expected != was
    assert changed > 50  # the rebinding changed many decisions: the test can tell a stale cache


def test_fast_frame_is_the_algebra_of_the_generators_draws_to_the_bit():
    # Each frame, recomputed here with rig.vec3's algebra (the project's one float implementation) from
    # rng.normal(0, rotation_std, 3) then rng.normal(0, position_std, 3) of default_rng(seed): the measured
    # tag pose exp(noise) R, p + noise, the displacement of CameraRig.platform_displacement, and the stamps,
    # all equal to the bit, over more than one noise block and a moving platform.
    rig = CameraRig()

    def platform(t_ns: int) -> Pose:
        s = t_ns * 1e-9
        turn = Rotation.from_rotvec([0.01 * np.sin(s), 0.02 * np.cos(s), -0.03 * s]).as_matrix()
        return rig.platform_nominal @ Pose(np.array([0.01 * s, -0.02, 0.005 * np.sin(3 * s)]), turn)

    camera = FastCamera(platform, rig, seed=4, latency_s=0.0421)
    rng = np.random.default_rng(4)
    frame_ns = 33_333_333
    for k in range(NOISE_BLOCK_FRAMES + 20):
        t_ns = k * frame_ns
        m = camera.capture(t_ns)
        truth = rig.tag_in_camera(platform(t_ns))
        turn = vec3.exp3(rng.normal(0.0, camera.rotation_std, 3).tolist())
        shift = rng.normal(0.0, camera.position_std, 3)
        R = np.array(vec3.mm(turn, vec3.mat(truth.rotation))).reshape(3, 3)
        p = truth.position + shift
        np.testing.assert_array_equal(m.tag_in_camera.position, p, err_msg=f"frame {k}")
        np.testing.assert_array_equal(m.tag_in_camera.rotation, R, err_msg=f"frame {k}")
        displacement = rig.platform_displacement(Pose(p, R))
        np.testing.assert_array_equal(m.displacement.position, displacement.position, err_msg=f"frame {k}")
        np.testing.assert_array_equal(m.displacement.rotation, displacement.rotation, err_msg=f"frame {k}")
        assert (m.t_capture_ns, m.t_available_ns, m.tag_id) == (t_ns, t_ns + 42_100_000, rig.tag.tag_id)
        assert m.tag_in_camera.rotation.shape == m.displacement.rotation.shape == (3, 3)
