"""Per-component timing of the scheduler: window counts equal the exact tick counts, windows tile the run,
step durations and (real time only) wake-up lateness are summarised; offloaded steps are counted."""

import pytest

from hil.engine import NS_PER_S, FunctionComponent, RealTime, Scheduler, System
from hil.engine.timing import ComponentTiming, TimingRecorder

MS = 1_000_000


def _windows(system, duration_ns, **kw):
    got: list[tuple[int, list[ComponentTiming]]] = []
    scheduler = Scheduler(system, timing_observers=[lambda t, s: got.append((t, list(s)))])
    return scheduler.run(duration_ns, **kw), got


def test_window_counts_are_the_exact_tick_counts(noisy_system):
    # 2 s of sim time: 30 Hz -> ticks 0..59 (60), 125 Hz -> 250, 33 Hz -> ticks at round(k 1e9 / 33) < 2e9,
    # k = 0..65 (66); per 1 s window: 30, 125, and 33 / 33 (k = 0..32 before 1 s: round(32e9/33) < 1e9)
    result, got = _windows(noisy_system(1), 2 * NS_PER_S)
    assert [t for t, _ in got] == [NS_PER_S, 2 * NS_PER_S]
    per_window = [{s.component: s.count for s in summaries} for _, summaries in got]
    assert per_window == [{"noise": 30, "filt": 125, "plant": 33}, {"noise": 30, "filt": 125, "plant": 33}]
    totals = {t.component: t for t in result.timing}
    exact = {"noise": 60, "filt": 250, "plant": 66}
    assert {name: t.count for name, t in totals.items()} == result.steps == exact
    for _, summaries in got:
        for s in summaries:
            assert 0 < s.step_us["median"] <= s.step_us["p99"] <= s.step_us["max"]
            assert s.lateness_us is None and s.overruns == 0  # as fast as possible: no lateness recorded
    # windows tile [0, 2 s)
    assert [(s.start_ns, s.end_ns) for _, ss in got for s in ss if s.component == "filt"] == [
        (0, NS_PER_S),
        (NS_PER_S, 2 * NS_PER_S),
    ]
    # the run's totals in the result dict (what the runner writes into the log's metadata)
    assert result.to_dict()["timing"]["filt"]["count"] == 250


def test_a_partial_last_window_is_closed_at_the_end(noisy_system):
    # 1.5 s: windows [0, 1 s) and [1 s, 1.5 s); 125 Hz ticks in [1, 1.5) s: k = 125..187 (63)
    result, got = _windows(noisy_system(1), 1_500 * MS)
    assert [t for t, _ in got] == [NS_PER_S, 1_500 * MS]
    assert [s.count for s in got[1][1] if s.component == "filt"] == [63]
    assert sum(s.count for _, ss in got for s in ss if s.component == "filt") == result.steps["filt"] == 188


def test_real_time_records_the_wake_up_lateness_per_component(noisy_system):
    result, got = _windows(noisy_system(1), 300 * MS, pacer=RealTime())
    (summaries,) = [s for _, s in got]
    filt = next(s for s in summaries if s.component == "filt")
    assert filt.count == 38  # 125 Hz ticks k = 0..37 in [0, 0.3 s)
    assert filt.lateness_us is not None and 0 <= filt.lateness_us["p50"] <= filt.lateness_us["max"]
    total = next(t for t in result.timing if t.component == "filt")
    assert total.lateness_us == filt.lateness_us  # one window: the totals are that window


@pytest.mark.parametrize("realtime", [False, True])
def test_offloaded_steps_are_counted_and_timed(realtime):
    s = System()
    s.add(FunctionComponent("src", lambda t, i: {"y": t}, rate_hz=100, outputs=("y",)))
    s.add(
        FunctionComponent(
            "slow", lambda t, i: {"z": i["u"]}, trigger="u", inputs=("u",), outputs=("z",), latency_ns=5 * MS
        )
    )
    s.connect("src.y", "slow.u")
    pacer = RealTime() if realtime else None
    result, got = _windows(s, 200 * MS, pacer=pacer)
    slow = next(t for t in result.timing if t.component == "slow")
    # triggered at each of the 20 src ticks; each finishes 5 ms later, before the next trigger (10 ms)
    assert slow.count == result.steps["slow"] == 20 and slow.skipped == 0
    assert slow.step_us is not None and slow.step_us["max"] > 0


def test_timing_period_must_be_a_positive_integer(noisy_system):
    with pytest.raises(ValueError, match="timing_period_ns"):
        Scheduler(noisy_system(1), timing_period_ns=0)
    with pytest.raises(ValueError, match="period_ns"):
        TimingRecorder(["a"], realtime=False, period_ns=1.5)


def test_step_statistics_by_hand():
    # durations 1, 2, 3, 4 and 90 us: median 3, max 90, mean (1 + 2 + 3 + 4 + 90) / 5 = 20 (what the
    # component costs the run: count x mean = 100 us), numpy's linear p99 at 4 + 0.96 * 86 = 86.56
    rec = TimingRecorder(["a"], realtime=False)
    rec.step_ns[0].extend([1000, 2000, 3000, 4000, 90000])
    rec.window(NS_PER_S, steps=[5], overruns=[0], skipped=[0], summarise=False)
    (total,) = rec.totals(NS_PER_S, steps=[5], overruns=[0], skipped=[0])
    assert total.step_us == {"median": 3.0, "p99": pytest.approx(86.56), "max": 90.0, "mean": 20.0}
