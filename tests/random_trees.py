"""Random kinematic trees for the compiled core's tests against Pinocchio (no robot's): shared by
tests/rig/native and tests/hil/control (the FDC's cycle)."""

import numpy as np
import pinocchio as pin


def _random_tree(seed: int, parents: list[int]) -> pin.Model:
    """RevoluteUnaligned joints with random axes, placements and inertias; ``parents[i]`` is joint i's
    parent (Pinocchio's joint ids, 0: the universe; depth first, as Pinocchio needs its subtrees
    contiguous)."""
    rng = np.random.default_rng(seed)
    model = pin.Model()
    for i, parent in enumerate(parents):
        axis = rng.normal(size=3)
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.3, 0.3, 3))
        joint = model.addJoint(
            parent, pin.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis)), placement, f"j{i}"
        )
        A = rng.normal(size=(3, 3))
        inertia = pin.Inertia(rng.uniform(0.2, 3.0), rng.uniform(-0.2, 0.2, 3), A @ A.T + 0.01 * np.eye(3))
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
    return model


def unaligned_chain(seed: int) -> pin.Model:
    """A 5-joint serial chain (each joint the previous one's child)."""
    return _random_tree(seed, [0, 1, 2, 3, 4])


def branched_tree(seed: int) -> pin.Model:
    """Five joints on two branches from the first (0 -> 1 -> 2, 0 -> 3 -> 4): Jacobian columns and inertia
    and Coriolis entries of joints on different branches are 0."""
    return _random_tree(seed, [0, 1, 2, 1, 4])
