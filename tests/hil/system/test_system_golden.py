"""The built-in scenarios' headline metrics pinned: a change that moves them is a change of the model or the
controllers, and must say so (update the numbers here and in docs/engine.md's table in the same commit).

The expected values are those of the full runs (seed 1, as fast as possible, no log) recorded when this test
was written; every performance round since the third session kept them identical to the bit. The tolerance
(1e-9 relative) admits a last-bit difference of a libm or a BLAS on another machine, not a change of method.
"""

import pytest

from hil.scenario import load_scenario
from hil.system.run import run_scenario

GOLDEN = {
    "valve-uvms-disturbed": {
        "position_error_norm": 0.07146882590146567,
        "max_force_n": 2.2129177343047717,
        "max_torque_nm": 0.1318454115004794,
        "o_total": 2960.3741609766334,
    },
    "pendulum": {
        "position_error_norm": 0.054056472787774146,
        "max_force_n": 36.8503601616921,
        "o_total": 4188.593872594174,
    },
    "chicken-head": {"position_error_norm": 0.08847506242177366, "max_force_n": 2.0666964283533162},
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_builtin_scenario_metrics_are_pinned(name):
    m = run_scenario(load_scenario(name)).metrics
    assert m["safety_stop"] is None and m["deadline_misses"] == 0
    for key, expected in GOLDEN[name].items():
        assert m[key] == pytest.approx(expected, rel=1e-9, abs=0), key
