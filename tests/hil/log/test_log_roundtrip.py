"""The run log read back with the mcap library itself, and with our reader; truncation; determinism."""

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from hil.engine import NS_PER_S, Scheduler
from hil.errors import BadInputError
from hil.frames import Pose
from hil.log import (
    FRAME_PARENT,
    Recorder,
    RunLog,
    format_log_info,
    iter_messages,
    log_info,
    read_poses,
    read_scalars,
    write_run_header,
    write_run_result,
)
from hil.log.schemas import quat_xyzw
from hil.scenario import load_scenario

MS = 1_000_000


def write_sample(path, n: int = 50, **kw) -> None:
    scenario = load_scenario("valve-uvms-disturbed")
    with RunLog(path, **kw) as log:
        write_run_header(log, scenario)
        for k in range(n):
            t = k * 8 * MS
            log.transforms(
                t,
                [
                    ("world", "vehicle", Pose.from_rpy([0.1 * k, 0, 0], [0, 0, 0.01 * k])),
                    ("vehicle", "platform", Pose(np.array([0, 0, 1.196]))),
                ],
            )
            log.pose("/tcp/pose", t, "world", Pose())
            log.wrench("/ft/wrench", t, "ft_sensor", np.arange(6.0) + k)
            log.joints("/arm/joints", t, ["j1", "j2"], [0.1, 0.2], [0.0, 0.0], [1.0, 2.0])
            log.scalars("/control/error", t, {"x": 1e-3 * k, "y": 0.0, "z": float("nan"), "norm": 1e-3 * k})
        log.event(n * 8 * MS, "contact: |f| = 2.3 N > 2 N")


def test_mcap_reader_sees_channels_schemas_metadata_attachment(tmp_path):
    path = tmp_path / "run.mcap"
    write_sample(path)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = {
            c.topic: (
                summary.schemas[c.schema_id].name,
                summary.schemas[c.schema_id].encoding,
                c.message_encoding,
            )
            for c in summary.channels.values()
        }
        assert got == {
            "/tf": ("foxglove.FrameTransforms", "jsonschema", "json"),
            "/tcp/pose": ("foxglove.PoseInFrame", "jsonschema", "json"),
            "/ft/wrench": ("hil.Wrench", "jsonschema", "json"),
            "/arm/joints": ("hil.JointState", "jsonschema", "json"),
            "/control/error": ("hil.Scalars", "jsonschema", "json"),
            "/events": ("foxglove.Log", "jsonschema", "json"),
        }
        assert summary.statistics.message_count == 5 * 50 + 1
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert {"scenario", "versions", "parameters"} <= set(meta)
        assert meta["scenario"]["name"] == "valve-uvms-disturbed" and meta["scenario"]["seed"] == "1"
        assert meta["parameters"]["disturbance.periods_s"] == "[3.0, 2.25, 4.5]"
        assert meta["versions"]["mcap"] == "1.6.0" and meta["versions"]["foxglove-sdk"] == "0.30.3"
        (att,) = list(reader.iter_attachments())
        assert att.name == "valve-uvms-disturbed.toml" and att.media_type == "application/toml"
        assert att.data.decode() == load_scenario("valve-uvms-disturbed").source_text


def test_messages_decode_to_what_was_written(tmp_path):
    path = tmp_path / "run.mcap"
    write_sample(path, n=3)
    tf = [m for m in iter_messages(path, "/tf")]
    assert [m.log_time_ns for m in tf] == [0, 8 * MS, 16 * MS]
    edge = tf[2].data["transforms"][0]
    assert edge["parent_frame_id"] == "world" and edge["child_frame_id"] == "vehicle"
    assert edge["translation"] == {"x": 0.2, "y": 0.0, "z": 0.0}
    # yaw 0.02 rad about z: q = (0, 0, sin 0.01, cos 0.01)
    assert edge["rotation"]["z"] == pytest.approx(np.sin(0.01)) and edge["rotation"]["w"] == pytest.approx(
        np.cos(0.01)
    )
    assert edge["timestamp"] == {"sec": 0, "nsec": 16_000_000}
    w = [m.data for m in iter_messages(path, "/ft/wrench")][1]
    assert w["force"] == {"x": 1.0, "y": 2.0, "z": 3.0} and w["torque"] == {"x": 4.0, "y": 5.0, "z": 6.0}
    err = [m.data for m in iter_messages(path, "/control/error")][2]
    assert err["z"] is None and err["x"] == pytest.approx(2e-3)  # NaN is written as null


def test_log_info_and_text(tmp_path):
    path = tmp_path / "run.mcap"
    write_sample(path)
    info = log_info(path)
    assert not info["truncated"] and info["message_count"] == 251
    assert (info["start_ns"], info["end_ns"]) == (0, 50 * 8 * MS)
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    assert counts == {
        "/tf": 50,
        "/tcp/pose": 50,
        "/ft/wrench": 50,
        "/arm/joints": 50,
        "/control/error": 50,
        "/events": 1,
    }
    text = format_log_info(path)
    assert "foxglove.FrameTransforms" in text and "0.400 s" in text and "valve-uvms-disturbed" in text
    assert "TRUNCATED" not in text


def test_truncated_file_is_read_as_far_as_possible(tmp_path):
    path = tmp_path / "run.mcap"
    write_sample(path, n=400, chunk_size=8 * 1024)  # many small chunks
    full = log_info(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    info = log_info(cut)
    assert info["truncated"] and info["truncated_reason"]
    assert 0 < info["message_count"] < full["message_count"]
    assert {c["topic"] for c in info["channels"]} <= {c["topic"] for c in full["channels"]}
    msgs = list(iter_messages(cut, "/tf"))
    assert 0 < len(msgs) < 400 and [m.log_time_ns for m in msgs] == [k * 8 * MS for k in range(len(msgs))]
    assert "TRUNCATED" in format_log_info(cut)


def test_finalised_on_keyboard_interrupt_and_exception(tmp_path):
    for exc in (KeyboardInterrupt, RuntimeError):
        path = tmp_path / f"{exc.__name__}.mcap"
        with pytest.raises(exc), RunLog(path) as log:
            log.scalars("/control/error", 0, {"x": 1.0})
            raise exc
        info = log_info(path)
        assert not info["truncated"] and info["message_count"] == 1


def test_frame_tree_and_bad_messages(tmp_path):
    # the bad messages themselves: test_log_background.test_checks_at_the_call, for both writers
    with RunLog(tmp_path / "x.mcap") as log:
        log.transforms(0, [("world", "my_marker", Pose())])  # frames outside the tree are free
    assert FRAME_PARENT["tool0"] == "wrist_3_link" and FRAME_PARENT["arm_base"] == "platform"
    with pytest.raises(FileExistsError):
        RunLog(tmp_path / "x.mcap").open()


def test_quaternion_matches_scipy():
    rots = Rotation.random(500, random_state=3)
    special = Rotation.from_rotvec(
        [[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], [0, 0, 0], [np.pi / 2, np.pi / 2, 0]]
    )
    for R in list(rots.as_matrix()) + list(special.as_matrix()):
        q = np.array(quat_xyzw(R))
        ref = Rotation.from_matrix(R).as_quat()
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12 and q[3] >= 0


def run_noisy_system(path, system) -> None:
    """The shared three-rate test system (tests/hil/conftest.py) logged through a scheduler observer."""
    s = system
    with RunLog(path) as log:
        rec = Recorder(log)
        rec.route("filt", "y", lambda lg, t, y: lg.scalars("/control/error", t, {"x": y}))
        rec.route(
            "plant", "y", lambda lg, t, y: lg.pose("/vehicle/pose", t, "world", Pose(np.array([y, 0.0, 0.0])))
        )
        result = Scheduler(s, observers=[rec]).run(2 * NS_PER_S)
        write_run_result(log, result.to_dict())


def test_same_seed_gives_identical_log_payloads(tmp_path, noisy_system):
    payloads = []
    for i, seed in enumerate((5, 5, 6)):
        run_noisy_system(tmp_path / f"{i}.mcap", noisy_system(seed))
        payloads.append([(m.topic, m.log_time_ns, m.data) for m in iter_messages(tmp_path / f"{i}.mcap")])
    assert len(payloads[0]) == 250 + 66
    assert payloads[0] == payloads[1]
    assert payloads[0] != payloads[2]
    result = log_info(tmp_path / "0.mcap")["metadata"]["result"]
    assert (
        result["steps.filt"] == "250" and result["steps.plant"] == "66" and result["interrupted"] == "false"
    )


def test_read_poses_and_scalars_as_arrays(tmp_path):
    path = tmp_path / "run.mcap"
    write_sample(path, n=4)
    t, p, q = read_poses(path, "/tcp/pose")
    assert (
        t.tolist() == [0, 8 * MS, 16 * MS, 24 * MS] and p.shape == (4, 3) and q.tolist() == [[0, 0, 0, 1]] * 4
    )
    t, v = read_scalars(path, "/control/error", ["x", "z"])
    assert v[:, 0] == pytest.approx([0, 1e-3, 2e-3, 3e-3]) and np.isnan(v[:, 1]).all()
    with pytest.raises(BadInputError, match="no messages on '/vehicle/pose'"):
        read_poses(path, "/vehicle/pose")
    with pytest.raises(BadInputError, match="no such log file"):
        log_info(tmp_path / "missing.mcap")
