"""tuple_getter against the plain tuple comprehension it stands for."""

import pytest

from hil.getters import tuple_getter


@pytest.mark.parametrize("keys", [[], [2], [0, 3], [3, 1, 1, 0]])
def test_sequence_entries_as_a_tuple(keys):
    values = [10.0, 11.0, 12.0, 13.0]
    assert tuple_getter(keys)(values) == tuple(values[k] for k in keys)


def test_mapping_entries_as_a_tuple_also_for_one_key():
    signals = {"q": 1, "qd": 2, "f": 3}
    assert tuple_getter(["f", "q"])(signals) == (3, 1)
    assert tuple_getter(["qd"])(signals) == (2,)  # itemgetter alone would give the bare 2
    with pytest.raises(KeyError):
        tuple_getter(["tau"])(signals)
