"""The log's compiled numbers (hil.log.native, rig/native/log_core.c): the characters of float.__repr__ (the
reference: CPython's own repr) on random doubles of every kind, a transform's texts against
hil.log.schemas.quaternion's (the Python code) to the bit, and the Python path where the module is not there
or fails its check."""

import math
import sys
import warnings

import numpy as np
import pytest

from hil.log import json_text, native, schemas

module = native.load()
needs_module = pytest.mark.skipif(module is None, reason="no C compiler or Python headers: the Python path")


def random_doubles(seed: int, n: int) -> list[float]:
    """Finite doubles: random bit patterns (every exponent, subnormals), normals scaled by 10^-20..10^20,
    the same rounded to 0-7 decimals (short digit strings), integers around 2^53 and 1e16, and powers of two
    (their rounding interval is lopsided) with their neighbours."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, np.iinfo(np.uint64).max, size=n, dtype=np.uint64, endpoint=True)
    patterns = [v for v in bits.view(np.float64).tolist() if math.isfinite(v)]
    scaled = rng.standard_normal(n) * 10.0 ** rng.integers(-20, 21, n)
    rounded = np.round(scaled, int(rng.integers(0, 8)))
    integers = rng.integers(-(2**55), 2**55, n).astype(np.float64)
    near_1e16 = 1e16 + rng.integers(-1000, 1000, n // 10).astype(np.float64)
    powers = np.ldexp(1.0, np.arange(-1074, 1024))
    neighbours = np.concatenate([np.nextafter(powers, 0.0), np.nextafter(powers, np.inf)])
    values = [*patterns, *scaled.tolist(), *rounded.tolist(), *integers.tolist(), *near_1e16.tolist()]
    values += [*powers.tolist(), *neighbours[np.isfinite(neighbours)].tolist()]
    return values + [-v for v in values[: n // 2]]


@needs_module
def test_compiled_texts_are_float_repr_on_random_doubles():
    """~260 000 doubles against float.__repr__, character for character; join is the comma-joined texts."""
    for seed in range(2):
        values = random_doubles(seed, 40_000)
        assert module.texts(values) == tuple(map(float.__repr__, values))
        assert module.join(values) == ",".join(map(float.__repr__, values))


@needs_module
def test_compiled_texts_at_the_layout_boundaries():
    # positional for -4 < decpt <= 16 (value = 0.d1d2... x 10^decpt), else d.ddde+XX: as repr writes them
    values = [1e-5, 1e-4, 0.00012345, 9.999999999999999e-5, 1e15, 1e16, 1.5e16, 9999999999999998.0, 1e17]
    values += [123456789012345680.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e100, 1e-100]
    values += [0.0, -0.0, 1.0, -1.0, 0.1, 0.3, 2 / 3, 100.0, 1e22, 1e21, 2.0**60, 2.0**-1022]
    assert module.texts(values) == tuple(map(float.__repr__, values))
    assert module.texts([]) == () and module.join([]) == ""


@needs_module
def test_compiled_texts_refuse_what_repr_would_not_write():
    # a NaN or an infinity: None (json_text raises NonFiniteError); a non-float: TypeError (as float.__repr__)
    for bad in (math.nan, math.inf, -math.inf):
        assert module.texts([1.0, bad]) is None and module.join([bad]) is None
    with pytest.raises(TypeError):
        module.texts([1])
    with pytest.raises(TypeError):
        float.__repr__(1)  # the Python path's refusal, for the same input
    assert module.texts([np.float64(0.1)]) == ("0.1",)  # a float subclass is a float
    big = random_doubles(5, 200)  # more than the stack buffers (64 numbers)
    assert module.join(big) == ",".join(map(float.__repr__, big))


def test_python_path_and_json_text_agree(monkeypatch):
    """Without the module, json_text's texts and numbers are float.__repr__ (python_texts/python_join), and
    a NaN raises NonFiniteError on both paths."""
    values = random_doubles(3, 2_000)
    assert native.python_texts(values) == tuple(map(float.__repr__, values))
    assert native.python_join(values) == ",".join(map(float.__repr__, values))
    compiled_text = json_text.numbers(values)
    monkeypatch.setattr(json_text, "_texts", native.python_texts)
    monkeypatch.setattr(json_text, "_join", native.python_join)
    assert json_text.numbers(values) == compiled_text == "[" + ",".join(map(repr, values)) + "]"
    assert json_text.texts(values[:7]) == tuple(map(repr, values[:7]))
    with pytest.raises(json_text.NonFiniteError):
        json_text.texts([0.0, math.nan])
    with pytest.raises(json_text.NonFiniteError):
        json_text.numbers([math.inf])


def test_a_module_that_differs_from_repr_is_not_used(monkeypatch):
    """The load-time check: a module whose text differs from repr on the sample warns and is replaced by the
    Python path (simulated by a sample repr cannot agree with: the check compares against python_texts)."""
    if module is None:
        pytest.skip("no module to check")
    monkeypatch.setattr(native, "python_texts", lambda values: ("not a repr",))
    monkeypatch.setattr(native, "_loaded", False)
    monkeypatch.setattr(native, "_module", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert native.load() is None
    assert any(issubclass(w.category, RuntimeWarning) and "differs" in str(w.message) for w in caught)
    assert native.functions()[1] is native.python_join


def test_pow5_tables_are_ryus():
    """Two entries of Ryu's published d2s_full_table.h (DOUBLE_POW5_INV_SPLIT[0], [1] and DOUBLE_POW5_SPLIT
    [0], [1]) and the sizes."""
    inv, pos = (np.frombuffer(t, dtype=np.uint64).reshape(-1, 2) for t in native.pow5_tables())
    assert inv.shape == (342, 2) and pos.shape == (326, 2)
    assert inv[0].tolist() == [1, 2305843009213693952]
    assert inv[1].tolist() == [11068046444225730970, 1844674407370955161]
    assert pos[0].tolist() == [0, 1152921504606846976]
    assert pos[1].tolist() == [0, 1441151880758558720]
    assert sys.byteorder == "little" or module is None  # the tables are handed over in native order


def test_encoders_use_the_texts():
    """A message's numbers are the texts json.dumps writes (repr), whichever path computes them."""
    values = random_doubles(4, 100)[:6]
    text = schemas.wrench_json(0, "f", np.array(values))
    assert all(repr(v) in text for v in values)


def random_transforms(seed: int) -> list[list[float]]:
    """Transforms' 12 numbers: random rotations and half turns (all four of Shepperd's branches, w ~ 0),
    rotations with their exact zeros signed, random non-orthogonal matrices at scales 1e-160..1e160 (tiny
    and huge squares, overflowing traces), matrices whose normalisation divides by zero."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.choice([np.pi, np.pi - 1e-9, np.pi - 1e-6, np.pi - 1e-3, 1e-9], size=300)
    matrices = [*Rotation.random(3000, random_state=seed).as_matrix()]
    matrices += [*Rotation.from_rotvec(axes * angles[:, None]).as_matrix()]
    for d in ([1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], [1.0, 1.0, 1.0]):
        M = np.diag(d)
        M[M == 0.0] = -0.0
        matrices.append(M)
    scales = 10.0 ** rng.integers(-160, 161, size=(3000, 1, 1))
    matrices += [*(rng.normal(size=(3000, 3, 3)) * scales)]
    matrices += [np.zeros((3, 3)), -np.eye(3), np.diag([-1.0, -1.0, -1.0]) * 1e308]
    out = []
    for M in matrices:
        T = np.c_[M, rng.normal(size=3) * 10.0 ** rng.integers(-5, 6)]
        out.append(T.ravel().tolist())
    return out


def schemas_transform_texts(numbers: list) -> tuple[str, ...] | BaseException:
    """The Python code's answer: the texts, or the exception it raises."""
    m00, m01, m02, x, m10, m11, m12, y, m20, m21, m22, z = map(float, numbers)
    try:
        return json_text.texts((x, y, z, *schemas.quaternion(m00, m01, m02, m10, m11, m12, m20, m21, m22)))
    except (ArithmeticError, ValueError) as exc:
        return exc


@needs_module
def test_compiled_transform_texts_are_the_python_codes_to_the_bit():
    """~9 600 transforms, 6 000+ answered by the module: where it answers, the texts (so the bits) of
    schemas.quaternion and repr; where the Python code raises (a zero norm, an overflowing square) or meets
    a non-finite number, and where a square is out of the normal range, it leaves the Python code the
    answer (None)."""
    answered = declined = 0
    for numbers in random_transforms(1):
        compiled = module.transform_texts(numbers)
        expected = schemas_transform_texts(numbers)
        if compiled is None:
            declined += 1
        else:
            answered += 1
            assert compiled == expected, numbers
    assert answered > 6_000 and declined > 0  # the scaled matrices reach the Python code


@needs_module
def test_compiled_transform_texts_decline_what_is_not_12_finite_floats():
    identity = np.eye(4)[:3].ravel().tolist()
    assert module.transform_texts(identity) == ("0.0", "0.0", "0.0", "0.0", "0.0", "0.0", "1.0")
    for bad in (identity[:11], [*identity[:3], 1, *identity[4:]], [*identity[:3], math.nan, *identity[4:]]):
        assert module.transform_texts(bad) is None
    # a zero matrix: trace 0 >= max 0, s = 2 sqrt(1) = 2, (0, 0, 0, 0.5) normalised to (0, 0, 0, 1) by hand
    assert module.transform_texts([0.0] * 12) == ("0.0", "0.0", "0.0", "0.0", "0.0", "0.0", "1.0")


def test_transforms_encode_the_same_without_the_module(monkeypatch):
    """The frame tree's text with the module's transform_texts and with the Python code alone."""
    edges = [("a", "b", [n[0:4], n[4:8], n[8:12]]) for n in random_transforms(2)[:3000:7]]
    edges = [e for e in edges if not isinstance(schemas_transform_texts(sum(e[2], [])), BaseException)]
    with_module = schemas.frame_transforms_json(5, edges)
    schemas._numbers_cache.clear()
    monkeypatch.setattr(schemas, "_transform_texts", lambda numbers: None)
    assert schemas.frame_transforms_json(5, edges) == with_module
    schemas._numbers_cache.clear()
