"""`hil rig check` for the Stewart platform: feedback alive, counter intact, state, home pose, FK consistency.

Read-only: the check never moves the platform (it sends Command with Enable = 0 as the heartbeat).
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Mapping
from typing import Any

import numpy as np

from rig.check import CheckRow, check_connected, config_value
from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.geometry import DEFAULT_GEOMETRY, ForwardKinematicsError, StewartGeometry, forward_kinematics
from rig.stewart.interface import PlatformState
from rig.stewart.simulated import SimulatedStewartController

DEVICE = "stewart"
HOME_TOLERANCE_M = 0.002
HOME_TOLERANCE_RAD = np.radians(0.5)


def check(driver: CanStewartPlatform, window_s: float = 0.3, timeout_s: float = 2.0) -> list[CheckRow]:
    """Run ``driver`` (threaded, 33 Hz) for ``window_s`` after the first feedback; rows of what it saw."""
    driver.disable()
    driver.start()
    deadline = time.monotonic() + timeout_s
    status = driver.read_status()
    while status.counter is None and time.monotonic() < deadline:
        time.sleep(0.01)
        status = driver.read_status()
    if status.counter is None:
        return [CheckRow(DEVICE, "feedback", f"no Status frame in {timeout_s} s", False)]
    first_gaps = status.counter_gaps
    time.sleep(window_s)
    status = driver.read_status()
    rows = [
        CheckRow(DEVICE, "feedback", f"age {status.feedback_age_s * 1e3:.0f} ms", not status.stale),
        CheckRow(
            DEVICE, "counter gaps", str(status.counter_gaps - first_gaps), status.counter_gaps == first_gaps
        ),
        CheckRow(DEVICE, "malformed frames", str(status.malformed_frames), status.malformed_frames == 0),
        CheckRow(
            DEVICE,
            "state",
            status.state.name if status.state is not None else "unknown",
            status.state in (PlatformState.DISABLED, PlatformState.ENABLED),
        ),
    ]
    g = driver.geometry
    if status.leg_lengths is None or status.pose is None:
        return [*rows, CheckRow(DEVICE, "home pose", "no leg/pose feedback", False)]
    legs = status.leg_lengths
    in_stroke = bool(np.all(legs >= g.leg_min) and np.all(legs <= g.leg_max))
    rows.append(CheckRow(DEVICE, "legs in stroke", f"{legs.min():.4f}..{legs.max():.4f} m", in_stroke))
    home = g.home_pose()
    position_error = float(np.linalg.norm(status.pose.position - home.position))
    angle_error = float(np.linalg.norm(status.pose.rpy()))
    rows.append(
        CheckRow(
            DEVICE,
            "home pose",
            f"{position_error * 1e3:.2f} mm, {np.degrees(angle_error):.2f} deg",
            bool(position_error < HOME_TOLERANCE_M and angle_error < HOME_TOLERANCE_RAD),
        )
    )
    try:
        fk = forward_kinematics(g, legs, initial=status.pose, tol=1e-9)
        fk_error = float(np.linalg.norm(fk.position - status.pose.position))
        rows.append(CheckRow(DEVICE, "FK(legs) vs pose", f"{fk_error * 1e3:.3f} mm", fk_error < 1e-4))
    except ForwardKinematicsError as exc:
        rows.append(CheckRow(DEVICE, "FK(legs) vs pose", str(exc), False))
    return rows


def check_simulated(geometry: StewartGeometry = DEFAULT_GEOMETRY) -> list[CheckRow]:
    """The check against a SimulatedStewartController on a private in-process CAN bus (both threaded)."""
    channel = f"vms-hil-check-{uuid.uuid4().hex}"
    controller = SimulatedStewartController(open_bus("inprocess", channel), geometry)
    driver = CanStewartPlatform(open_bus("inprocess", channel), geometry)
    controller.start()
    try:
        return check(driver)
    finally:
        driver.close()
        controller.close()


def check_from_config(section: Mapping[str, Any] | None) -> list[CheckRow]:
    """``[stewart]`` of RIG.toml: interface (a python-can name), channel; None checks the simulated one."""
    if section is None:
        return check_simulated()
    interface = config_value(section, "interface", str, DEVICE)
    channel = config_value(section, "channel", str, DEVICE)
    bitrate = config_value(section, "bitrate", int, DEVICE, default=1_000_000)
    return check_connected(
        DEVICE,
        lambda: CanStewartPlatform(open_bus(interface, channel, bitrate=bitrate)),
        check,
        (Exception,),  # python-can raises interface-specific errors
        where=f"{interface}:{channel}",
    )
