"""What the monitor records each tick (the run metrics' samples and the log's), against the world read
directly: the tcp error as numpy computes it from World.tcp_in_world and the world reference
``nominal_base @ reference``, the wrenches and the in-task flags as given."""

import numpy as np
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from hil.planning.manipulability import DirectionalWeights
from hil.system.components import MonitorComponent
from rig.world import World

TICK_NS = 8_000_000


def test_monitor_records_equal_numpy_s_error_of_the_world_s_tcp_at_every_tick():
    # The arm servoed towards a joint target while the reference changes on some ticks (a trajectory) and
    # not on others (a hold): every tick's error is the numpy difference of the positions (to the bit), the
    # sample carries the same tcp and reference poses, and the lists hold one entry per tick.
    world = World()
    # a general rotation: products whose rounding depends on how they are summed
    nominal = Pose(np.array([0.4, -0.1, 0.9]), Rotation.from_rotvec([0.3, -0.2, 2.9]).as_matrix())
    monitor = MonitorComponent(world, nominal, 125.0, DirectionalWeights(), n_points=19)
    q0 = world.arm.q
    target = q0 + np.array([0.2, -0.15, 0.1, 0.05, -0.1, 0.2])
    rng = np.random.default_rng(4)
    references = [Pose(rng.normal(0.0, 0.2, 3)) for _ in range(3)]
    expected_errors, expected_in_task, wrenches = [], [], []
    reference = references[0]
    for k in range(60):
        t = k * TICK_NS
        if k:
            world.advance_to(t)
        world.arm.servo(q0 + (target - q0) * min(1.0, k / 40), np.zeros(6))
        if k in (20, 21, 35):  # new reference samples on these ticks
            reference = references[(k % 2) + 1]
        progress = 0.0 if k < 20 else min(1.0, (k - 20) / 30)
        f_m = rng.normal(0.0, 2.0, 6)
        wrenches.append(f_m)
        inputs = {"reference": reference, "progress": progress, "f_m": f_m, "vehicle_pose": None}
        sample = monitor.step(t, inputs)["sample"]
        tcp = world.tcp_in_world()[0]
        world_reference = nominal @ reference
        error = tcp.position - world_reference.position
        expected_errors.append(error)
        expected_in_task.append(progress > 0.0)
        assert sample.t_ns == t
        assert sample.tcp.position.tolist() == tcp.position.tolist()
        assert sample.tcp.rotation.tolist() == tcp.rotation.tolist()
        assert sample.reference.position.tolist() == world_reference.position.tolist()
        assert sample.reference.rotation.tolist() == world_reference.rotation.tolist()
        assert isinstance(sample.error, np.ndarray) and sample.error.tolist() == error.tolist()
    assert np.array(monitor.errors).tolist() == np.array(expected_errors).tolist()
    assert np.array_equal(np.array(monitor.wrenches), np.array(wrenches))
    assert monitor.in_task == expected_in_task
    assert np.abs(np.array(expected_errors)).max() > 1e-3  # the tcp moved: not a constant error
