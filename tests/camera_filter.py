"""The camera -> delay line -> base-motion filter chain at the arm's 125 Hz ticks, as the scenario runner
wires it (hil.system: camera 30 Hz, its latency in the measurements' availability, the filter fused with
what is due and predicted at each tick), for the tests of the filter and of its tuning."""

from collections.abc import Iterator

from hil.estimation.kalman import BaseMotionEstimate, BaseMotionFilter
from rig.camera import Camera, MeasurementDelayLine, TagMeasurement

TICK_NS = 8_000_000  # 125 Hz
FRAME_NS = round(1e9 / 30)


def filtered_ticks(
    camera: Camera, kf: BaseMotionFilter, seconds: float, first_frame: int = 0
) -> Iterator[tuple[int, BaseMotionEstimate, list[TagMeasurement]]]:
    """For each tick t = k TICK_NS, k = 1 .. seconds x 125: the frames captured up to t (from frame
    ``first_frame`` on) enter the delay line, those available at t are fused into ``kf``; yields
    (t, kf.predict(t), the measurements fused at t)."""
    line = MeasurementDelayLine()
    frame = first_frame
    for k in range(1, round(seconds * 125) + 1):
        t = k * TICK_NS
        while frame * FRAME_NS <= t:
            line.push(camera.capture(frame * FRAME_NS))
            frame += 1
        due = list(line.pop_due(t))
        for m in due:
            kf.update(m.t_capture_ns, m.displacement_vector())
        yield t, kf.predict(t), due
