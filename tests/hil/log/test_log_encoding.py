"""The log's encoders: quaternions from rotation matrices (array or rows of floats), the JSON text of
fixed-layout messages (against json.dumps of the message as a dict), frame tree edges as Poses or matrices."""

import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from hil.log import json_text, schemas
from hil.log.schemas import quat_xyzw


def rotations_with_half_turns() -> np.ndarray:
    """500 random rotations, and turns by pi, pi - 1e-9, pi - 1e-6, pi - 1e-3 about random axes (w ~ 0:
    Shepperd's method takes its x, y or z branch)."""
    rng = np.random.default_rng(11)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    axes = np.vstack([axes, np.eye(3), -np.eye(3)])
    angles = np.array([np.pi, np.pi - 1e-9, np.pi - 1e-6, np.pi - 1e-3])
    half = Rotation.from_rotvec((axes[:, None, :] * angles[None, :, None]).reshape(-1, 3))
    return np.concatenate([Rotation.random(500, random_state=7).as_matrix(), half.as_matrix()])


def test_quaternion_of_rows_equals_quaternion_of_array_and_scipy():
    for R in rotations_with_half_turns():
        q = quat_xyzw(R)
        # the rows form (ndarray.tolist, or a 4x4 homogeneous matrix's rows) is the same arithmetic: bit-equal
        T = np.eye(4)
        T[:3, :3] = R
        assert quat_xyzw(R.tolist()) == q
        assert quat_xyzw(T.tolist()) == q
        # scipy's quaternion (an independent implementation) up to the sign; ours keeps w >= 0
        ref = Rotation.from_matrix(R).as_quat()
        assert min(np.abs(np.array(q) - ref).max(), np.abs(np.array(q) + ref).max()) < 1e-12
        assert q[3] >= 0.0
        assert all(type(x) is float for x in q)


def dumps(message: dict) -> str:
    """What the log wrote before its JSON text encoders: json.dumps of the message as a dict."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False)


def test_json_text_equals_json_dumps_of_the_message_dict():
    """Each fixed-layout encoder's text against json.dumps of the message written out here as a dict, field
    by field from Foxglove's JSON schemas (foxglove.PoseInFrame, foxglove.FrameTransforms) and ours."""
    t_ns = 3_000_000_007
    stamp = {"sec": 3, "nsec": 7}
    R = Rotation.from_rotvec([0.3, -1.2, 2.9]).as_matrix()
    p = np.array([0.1, -2.5e-17, 1e16])
    pose = Pose(p, R)
    x, y, z, w = quat_xyzw(R)
    position = {"x": 0.1, "y": -2.5e-17, "z": 1e16}
    orientation = {"x": x, "y": y, "z": z, "w": w}
    expected = {
        "timestamp": stamp,
        "frame_id": "world",
        "pose": {"position": position, "orientation": orientation},
    }
    assert schemas.pose_in_frame_json(t_ns, "world", pose) == dumps(expected)

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p

    def edge(parent: str, child: str) -> dict:
        return {
            "timestamp": stamp,
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": position,
            "rotation": orientation,
        }

    text = schemas.frame_transforms_json(t_ns, [("world", "vehicle", pose), ("tool0", "tcp", T.tolist())])
    assert text == dumps({"transforms": [edge("world", "vehicle"), edge("tool0", "tcp")]})

    f = [1.5, -2.0, 0.0, -0.0, 3.25e-5, 7.0]
    expected = {
        "timestamp": stamp,
        "frame_id": "ft_sensor",
        "force": {"x": 1.5, "y": -2.0, "z": 0.0},
        "torque": {"x": -0.0, "y": 3.25e-5, "z": 7.0},
    }
    assert schemas.wrench_json(t_ns, "ft_sensor", np.array(f)) == dumps(expected)
    # an integer vector is written as JSON floats (2.0, not 2), as float() of each element is
    ints = schemas.wrench_json(t_ns, "ft_sensor", np.arange(6))
    assert json.loads(ints)["force"] == {"x": 0.0, "y": 1.0, "z": 2.0} and '"y":1.0' in ints

    names = ["joint_1", 'odd "name"']
    expected = {
        "timestamp": stamp,
        "name": names,
        "position": [0.5, -1.0],
        "velocity": [],
        "effort": [2.0, 3.0],
    }
    assert schemas.joint_state_json(t_ns, names, np.array([0.5, -1.0]), (), [2, 3]) == dumps(expected)


def test_scalars_text_keeps_the_given_order_and_writes_non_finite_as_null():
    values = {"o": np.float64(0.25), "sigma_min": np.nan, "x": -np.inf, "n": 3}
    expected = {"timestamp": {"sec": 0, "nsec": 12}, "o": 0.25, "sigma_min": None, "x": None, "n": 3.0}
    assert schemas.scalars_json(12, values) == dumps(expected)


def test_json_text_rejects_non_finite_numbers():
    for encode in (
        lambda: schemas.pose_in_frame_json(0, "world", Pose(np.array([0.0, np.inf, 0.0]))),
        lambda: schemas.wrench_json(0, "ft_sensor", np.array([0, 0, 0, 0, np.nan, 0])),
        lambda: schemas.joint_state_json(0, ["a"], [np.nan]),
        lambda: schemas.frame_transforms_json(
            0, [("a", "b", [[np.nan, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]])]
        ),
    ):
        with pytest.raises(json_text.NonFiniteError):
            encode()


def test_template_follows_the_schema_property_order():
    schema = {"type": "object", "properties": {"b": {"type": "integer"}, "a%": {"type": "number"}}}
    assert json_text.template(schema) % (1, 0.5) == '{"b":1,"a%":0.5}'
    with pytest.raises(ValueError, match="no fixed JSON layout"):
        json_text.template({"type": ["number", "null"]})


def test_frame_edge_as_pinocchio_matrix_equals_pose_composition():
    """A link in its parent link: Pinocchio's SE3.actInv as homogeneous rows (how hil.system.run encodes the
    arm's links) against hil.frames' Pose algebra (parent.inverse() @ child), to rounding."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        R1, R2 = Rotation.random(2, random_state=int(rng.integers(1 << 30))).as_matrix()
        p1, p2 = rng.normal(size=3), rng.normal(size=3)
        M1, M2 = pin.SE3(R1, p1), pin.SE3(R2, p2)
        from_pin = json.loads(
            schemas.frame_transforms_json(0, [("a", "b", M1.actInv(M2).homogeneous.tolist())])
        )
        from_pose = json.loads(
            schemas.frame_transforms_json(0, [("a", "b", Pose(p1, R1).inverse() @ Pose(p2, R2))])
        )
        a, b = from_pin["transforms"][0], from_pose["transforms"][0]
        for part in ("translation", "rotation"):
            assert a[part].keys() == b[part].keys()
            for k, v in a[part].items():
                assert abs(v - b[part][k]) < 1e-12


def quat_xyzw_before(rows: list) -> tuple[float, float, float, float]:
    """The quaternion as hil.log.schemas wrote it before ``quaternion`` (a tuple q indexed), kept here as the
    bitwise reference: the log's bytes must not change."""
    import math

    (m00, m01, m02, *_), (m10, m11, m12, *_), (m20, m21, m22, *_) = rows[0], rows[1], rows[2]
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    if q[3] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def bits(values) -> list[bytes]:
    return [np.float64(v).tobytes() for v in values]


def test_quaternion_is_the_former_quaternion_to_the_bit():
    """Rotations (random, half turns), rotations with exact zeros of either sign, and non-orthogonal
    matrices (every branch and the normalisation at work): the same bits as the former code."""
    rng = np.random.default_rng(17)
    matrices = list(rotations_with_half_turns())
    signed_zeros = [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for M in signed_zeros:
        M = M.copy()
        M[M == 0.0] = -0.0
        matrices.append(M)
    matrices += list(rng.normal(size=(2000, 3, 3)))
    for M in matrices:
        rows = M.tolist()
        expected = quat_xyzw_before(rows)
        assert bits(schemas.quat_xyzw(rows)) == bits(expected)
        assert bits(schemas.quaternion(*rows[0], *rows[1], *rows[2])) == bits(expected)


def test_template_parts_join_to_the_template():
    for schema, keys in (
        (schemas.FRAME_TRANSFORM, ("parent_frame_id", "translation")),
        (schemas.POSE_IN_FRAME, ("frame_id", "pose")),
        (schemas.WRENCH, ("force",)),
    ):
        parts = json_text.template_parts(schema, *keys)
        assert "".join(parts) == json_text.template(schema) and len(parts) == len(keys) + 1
    assert json_text.template_parts(schemas.POSE_IN_FRAME, "pose")[1].startswith('"pose":')
    for keys in (("timestamp",), ("pose", "frame_id"), ("nope",)):
        with pytest.raises(ValueError):
            json_text.template_parts(schemas.POSE_IN_FRAME, *keys)


def test_transform_numbers_are_the_homogeneous_rows():
    R = Rotation.from_rotvec([0.3, -1.2, 2.9]).as_matrix()
    p = np.array([0.1, -2.5e-17, 1e16])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    expected = T[:3].ravel().tolist()
    assert schemas.transform_numbers(Pose(p, R)) == expected
    assert schemas.transform_numbers(T.tolist()) == expected == schemas.transform_numbers(T[:3].tolist())


def test_repeated_transforms_give_the_text_of_their_bits():
    """The numbers' text is kept by the numbers' bits: a transform met again gives its text again; a signed
    zero (== 0.0, other text) and a different number each get their own; rows of numpy floats or integers
    give the text of the same values as Python floats (each is taken as float); and all of it is the text
    json.dumps writes, also after the store was emptied."""
    plus = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
    minus = [[1.0, -0.0, 0.0, -0.0], [0.0, 1.0, -0.0, 0.0], [-0.0, 0.0, 1.0, 0.0]]
    as_numpy = np.array(plus).tolist()
    as_numpy_scalars = [[np.float64(v) for v in row] for row in plus]
    as_ints = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]

    def expected(rows: list) -> dict:
        x, y, z, w = quat_xyzw_before(rows)
        return {
            "transforms": [
                {
                    "timestamp": {"sec": 0, "nsec": 5},
                    "parent_frame_id": "a",
                    "child_frame_id": "b",
                    "translation": {"x": float(rows[0][3]), "y": float(rows[1][3]), "z": float(rows[2][3])},
                    "rotation": {"x": x, "y": y, "z": z, "w": w},
                }
            ]
        }

    float_rows = [[float(v) for v in row] for row in minus]
    assert '"x":-0.0' in dumps(expected(float_rows))  # the signed zero shows in the text
    for _ in range(2):
        for rows, reference in (
            (plus, plus),
            (minus, float_rows),
            (plus, plus),
            (as_numpy, plus),
            (as_numpy_scalars, plus),
            (as_ints, plus),
        ):
            assert schemas.frame_transforms_json(5, [("a", "b", rows)]) == dumps(expected(reference))
        schemas._numbers_cache.clear()
    # more distinct transforms than the store holds: it is emptied, the texts stay right
    rng = np.random.default_rng(2)
    for _ in range(schemas._NUMBERS_CACHE_SIZE + 10):
        rows = np.c_[Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix(), rng.normal(size=3)]
        assert schemas.frame_transforms_json(5, [("a", "b", rows.tolist())]) == dumps(expected(rows.tolist()))
    assert len(schemas._numbers_cache) <= schemas._NUMBERS_CACHE_SIZE


def test_scalars_with_odd_field_names_and_the_fields_form():
    """Names with '%' and quotes go through the template as their JSON text; the (names, values) form the
    background writer calls is the same text; a field order of its own gets its own template."""
    values = {'a%d"b': 1.5, "%s": -0.0, "c": np.nan}
    expected = {"timestamp": {"sec": 1, "nsec": 2}, 'a%d"b': 1.5, "%s": -0.0, "c": None}
    assert schemas.scalars_json(1_000_000_002, values) == dumps(expected)
    assert schemas.scalars_fields_json(1_000_000_002, list(values), list(values.values())) == dumps(expected)
    swapped = {"c": 2.0, "%s": 1.0}
    expected = {"timestamp": {"sec": 0, "nsec": 0}, "c": 2.0, "%s": 1.0}
    assert schemas.scalars_json(0, swapped) == dumps(expected)
