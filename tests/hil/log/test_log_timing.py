"""/engine/timing in the run log: read back with the mcap reader, its JSON schema, and counts equal to the
exact tick counts of the components over the run."""

import json

from mcap.reader import make_reader

from hil.engine import NS_PER_S, Scheduler
from hil.log import RunLog, format_log_info, log_info
from hil.log.channels import channel_table


def _run_logged(path, system, duration_ns):
    with RunLog(path) as log:
        result = Scheduler(system, timing_observers=[log.timing_observer]).run(duration_ns)
        log.timing_totals(result.timing)
    return result


def test_engine_timing_channel_schema_and_counts(tmp_path, noisy_system):
    path = tmp_path / "timing.mcap"
    _run_logged(path, noisy_system(1), 2 * NS_PER_S)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        (channel,) = [c for c in summary.channels.values() if c.topic == "/engine/timing"]
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding, channel.message_encoding) == (
            "hil.ComponentTiming",
            "jsonschema",
            "json",
        )
        declared = json.loads(schema.data)
        assert declared == channel_table()["/engine/timing"].schema  # the one definition, as written
        messages = [
            (m.log_time, json.loads(m.data)) for _, ch, m in reader.iter_messages(topics=["/engine/timing"])
        ]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    # two 1 s windows x three components, stamped at the window ends
    assert len(messages) == 6
    assert sorted({t for t, _ in messages}) == [NS_PER_S, 2 * NS_PER_S]
    for _, msg in messages:
        assert set(msg) == set(declared["properties"])  # every field of the schema, no other
        assert msg["step_median_us"] <= msg["step_p99_us"] <= msg["step_max_us"]
        assert 0 < msg["step_mean_us"] <= msg["step_max_us"]
        assert msg["lateness_p50_us"] is None  # as fast as possible
    counts: dict[str, int] = {}
    for _, msg in messages:
        counts[msg["component"]] = counts.get(msg["component"], 0) + msg["count"]
    # exact tick counts over [0, 2 s): 125 Hz -> 250, 30 Hz -> 60, 33 Hz -> round(k 1e9/33) < 2e9: 66
    assert counts == {"filt": 250, "noise": 60, "plant": 66}
    # the end-of-run totals: the 'timing' metadata record, one JSON object per component
    totals = {name: json.loads(v) for name, v in meta["timing"].items()}
    assert {name: t["count"] for name, t in totals.items()} == counts
    assert totals["filt"]["start_ns"] == 0 and totals["filt"]["end_ns"] == 2 * NS_PER_S


def test_log_info_lists_engine_timing(tmp_path, noisy_system):
    path = tmp_path / "timing.mcap"
    _run_logged(path, noisy_system(1), 2 * NS_PER_S)
    rows = {c["topic"]: c for c in log_info(path)["channels"]}
    assert rows["/engine/timing"]["schema"] == "hil.ComponentTiming" and rows["/engine/timing"]["count"] == 6
    text = format_log_info(path)
    (line,) = [ln for ln in text.splitlines() if "/engine/timing" in ln]
    assert "hil.ComponentTiming" in line and line.split()[-1] == "6"
    assert "timing" in text.split("metadata:")[1]
