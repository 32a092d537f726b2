"""The fast camera's noise and latency, the delay line, and the asynchronous detection worker."""

import threading

import numpy as np
import pytest

from hil.frames import Pose
from rig.camera import Camera, CameraRig, FastCamera, MeasurementDelayLine, RenderedCamera, TagMeasurement
from rig.camera.frames import displacement_covariance
from rig.camera.worker import MAX_KEPT_ERRORS, AsyncTagDetector


def test_cameras_implement_the_protocol():
    # Camera's methods on a platform displaced by a known pose (5 mm sideways, 1 cm up): capture stamps the
    # frame at t and makes it available latency_s later, and measures that displacement (the fast camera
    # without noise to round-off; the rendered one within 2 mm, its detection's error); close releases.
    rig = CameraRig()
    displacement = Pose(np.array([0.0, 0.005, 0.01]))

    def truth(t: float) -> Pose:
        return rig.platform_nominal @ displacement

    cameras = [
        (FastCamera(truth, rig, position_std=np.zeros(3), rotation_std=np.zeros(3), latency_s=0.05), 1e-9),
        (RenderedCamera(truth, rig, latency_s=0.05), 2e-3),
    ]
    for camera, tolerance in cameras:
        assert isinstance(camera, Camera)
        measurement = camera.capture(10**9)
        assert measurement is not None
        assert (measurement.t_capture_ns, measurement.t_available_ns) == (10**9, 10**9 + 50_000_000)
        np.testing.assert_allclose(measurement.displacement.position, displacement.position, atol=tolerance)
        camera.close()


def test_fast_camera_noise_spread_matches_the_propagated_covariance():
    # Monte Carlo over 4000 frames vs the first-order covariance (numerical Jacobian of the displacement
    # map): the standard deviations agree within 6 % (sampling error of a std over 4000 draws is ~1 %).
    rig = CameraRig()
    camera = FastCamera(lambda t: rig.platform_nominal, rig, seed=3)
    samples = np.array([camera.capture(k).displacement_vector() for k in range(4000)])
    predicted = np.sqrt(np.diag(camera.measurement_covariance()))
    np.testing.assert_allclose(samples.std(axis=0), predicted, rtol=0.06)
    assert np.all(np.abs(samples.mean(axis=0)) < 4 * predicted / np.sqrt(4000))  # unbiased
    # By hand: the tag's orientation error about the camera's z axis (0.1 deg) swings the inferred platform
    # origin sideways (y) about the tag by its lever arm, 0.6 m tag distance + 0.2 m camera offset, giving
    # 0.8 m x 0.1 deg = 1.40 mm, plus the y position noise (0.1 mm) and 0.1 m x the 0.02 deg roll error.
    by_hand = np.sqrt((0.8 * np.radians(0.1)) ** 2 + 1e-4**2 + (0.1 * np.radians(0.02)) ** 2)
    np.testing.assert_allclose(predicted[1], by_hand, rtol=0.01)


def test_displacement_covariance_of_pure_position_noise_is_the_rotated_noise():
    # With no rotation noise the displacement noise is the tag position noise seen from the platform
    # (camera axes = platform axes here): the same per-axis variances, by hand.
    rig = CameraRig()
    cov = displacement_covariance(rig, np.array([1e-3, 2e-3, 3e-3]), np.zeros(3))
    np.testing.assert_allclose(np.diag(cov)[:3], [1e-6, 4e-6, 9e-6], rtol=1e-6)
    np.testing.assert_allclose(np.diag(cov)[3:], 0.0, atol=1e-18)


def test_fast_camera_latency_and_out_of_view():
    rig = CameraRig()
    camera = FastCamera(lambda t: rig.platform_nominal, rig, latency_s=0.07)
    m = camera.capture(5_000_000)
    assert (m.t_capture_ns, m.t_available_ns) == (5_000_000, 75_000_000)
    away = FastCamera(lambda t: rig.platform_nominal @ Pose(np.array([0.0, 0.5, 0.0])), rig)
    assert away.capture(0) is None  # 0.5 m sideways at 0.6 m: outside the 80 deg field of view
    with pytest.raises(ValueError, match="latency_s"):
        FastCamera(lambda t: rig.platform_nominal, rig, latency_s=-1.0)
    with pytest.raises(ValueError, match="position_std"):
        FastCamera(lambda t: rig.platform_nominal, rig, position_std=np.array([1.0, np.nan, 1.0]))


def test_delay_line_releases_in_availability_order():
    line = MeasurementDelayLine()
    made = [TagMeasurement(t, t + d, 0, Pose(), Pose()) for t, d in [(0, 90), (10, 30), (20, 50)]]
    for m in made:
        line.push(m)
    line.push(None)
    assert [m.t_capture_ns for m in line.pop_due(45)] == [10]
    assert [m.t_capture_ns for m in line.pop_due(100)] == [20, 0]  # available at 70, then 90
    assert len(line) == 0


def test_worker_detects_off_thread_and_keeps_capture_stamps():
    rig = CameraRig()
    displacement = Pose(np.array([0.01, 0.0, -0.01]))
    camera = RenderedCamera(lambda t: rig.platform_nominal @ displacement, rig, latency_s=0.0)
    threads = set()

    def detect(image: np.ndarray, t_capture_ns: int) -> TagMeasurement | None:
        threads.add(threading.get_ident())
        return camera.detect(image, t_capture_ns)

    clock = iter(range(10**9, 2 * 10**9, 10**6))
    with AsyncTagDetector(detect, clock_ns=lambda: next(clock)) as worker:
        results = []
        for k in range(3):
            worker.submit(camera.grab(k), k)
            results += worker.drain(timeout_s=5.0)
    assert [m.t_capture_ns for m in results] == [0, 1, 2]
    assert all(m.t_available_ns >= 10**9 for m in results)  # stamped by the worker's clock when done
    np.testing.assert_allclose(results[0].displacement.position, displacement.position, atol=2e-3)
    assert threads and threading.get_ident() not in threads


def test_worker_replaces_a_waiting_frame_and_survives_errors():
    release = threading.Event()
    seen = []

    def slow(image: np.ndarray, t_capture_ns: int) -> TagMeasurement | None:
        release.wait(5.0)
        if t_capture_ns == 99:
            raise RuntimeError("bad frame")
        seen.append(t_capture_ns)
        return TagMeasurement(t_capture_ns, t_capture_ns, 0, Pose(), Pose())

    worker = AsyncTagDetector(slow, clock_ns=lambda: 0)
    try:
        worker.submit(np.zeros((2, 2), np.uint8), 1)  # taken by the worker, which blocks
        for _ in range(200):  # wait (bounded) until the worker has taken frame 1
            if worker.busy:
                break
            threading.Event().wait(0.005)
        worker.submit(np.zeros((2, 2), np.uint8), 2)  # waits
        worker.submit(np.zeros((2, 2), np.uint8), 3)  # replaces 2
        assert worker.poll() == []  # never blocks
        release.set()
        done = worker.drain(timeout_s=5.0)
        assert [m.t_capture_ns for m in done] == [1, 3] and worker.dropped == 1
        worker.submit(np.zeros((2, 2), np.uint8), 99)
        worker.drain(timeout_s=5.0)
        assert worker.failed == 1 and worker.missed == 0  # an exception is a failure, not a missed tag
        assert [str(e) for e in worker.errors] == ["bad frame"]
        for _ in range(MAX_KEPT_ERRORS + 4):  # the kept exceptions are bounded, the count is not
            worker.submit(np.zeros((2, 2), np.uint8), 99)
            worker.drain(timeout_s=5.0)
        assert worker.failed == MAX_KEPT_ERRORS + 5 and len(worker.errors) == MAX_KEPT_ERRORS
    finally:
        worker.close()
    with pytest.raises(RuntimeError, match="closed"):
        worker.submit(np.zeros((2, 2), np.uint8), 4)


def test_control_loop_keeps_ticking_while_the_worker_renders_and_detects():
    # A 125 Hz loop (simulated time, run as fast as it goes, a Kalman predict per tick as its work) submits
    # the platform pose of each 30 Hz frame to the worker and polls without waiting. It ticks on while a
    # frame is in work (the worker needs tens of ms per frame; a tick takes tens of us), frames that
    # arrive while one waits replace it, and every result carries the capture time of its frame.
    from hil.estimation.kalman import BaseMotionFilter

    rig = CameraRig()
    camera = RenderedCamera(lambda t: rig.platform_nominal, rig)
    kf = BaseMotionFilter()
    results, ticks_while_busy, submitted = [], 0, []
    with AsyncTagDetector(camera.detect_pose, clock_ns=lambda: 0) as worker:
        for k in range(1, 200_000):  # bounded; ends when every frame is accounted for
            t = k * 8_000_000
            if len(submitted) < 4 and t >= len(submitted) * round(1e9 / 30):
                worker.submit(rig.platform_nominal @ Pose(np.array([0.0, 0.001 * len(submitted), 0.0])), t)
                submitted.append(t)
            kf.predict(t)
            ticks_while_busy += worker.busy
            results += worker.poll()
            if len(submitted) == 4 and len(results) + worker.dropped == 4 and not worker.busy:
                break
    assert ticks_while_busy > 10
    captured = [m.t_capture_ns for m in results]
    assert results and captured == sorted(captured) and set(captured) <= set(submitted)
    assert len(results) + worker.dropped == len(submitted)
    for m in results:  # each result is the pose submitted for its capture time
        k = submitted.index(m.t_capture_ns)
        np.testing.assert_allclose(m.displacement.position, [0.0, 0.001 * k, 0.0], atol=1e-3)


def test_fast_camera_noise_is_the_seeded_generators_two_draws_per_frame():
    # The camera draws its noise ahead in blocks (NOISE_BLOCK_FRAMES frames at once); each frame must carry
    # the noise of rng.normal(0, rotation_std, 3) then rng.normal(0, position_std, 3) from default_rng(seed),
    # recomputed here with numpy and scipy: position = true + noise (exact), rotation = exp(noise) R_true
    # (scipy's exponential against the camera's own, to rounding).
    from scipy.spatial.transform import Rotation

    from rig.camera.sim import NOISE_BLOCK_FRAMES

    rig = CameraRig()
    platform = rig.platform_nominal @ Pose(
        np.array([0.01, -0.02, 0.005]), Rotation.from_rotvec([0.01, 0.02, -0.03]).as_matrix()
    )
    camera = FastCamera(lambda t: platform, rig, seed=9)
    truth = rig.tag_in_camera(platform)
    rng = np.random.default_rng(9)
    for k in range(NOISE_BLOCK_FRAMES + 10):
        m = camera.capture(k)
        turn = Rotation.from_rotvec(rng.normal(0.0, camera.rotation_std, 3)).as_matrix()
        shift = rng.normal(0.0, camera.position_std, 3)
        np.testing.assert_array_equal(m.tag_in_camera.position, truth.position + shift, err_msg=f"frame {k}")
        np.testing.assert_allclose(m.tag_in_camera.rotation, turn @ truth.rotation, rtol=0, atol=1e-15)
