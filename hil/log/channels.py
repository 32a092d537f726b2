"""The one definition of the log's channels: both sinks (the MCAP file and the live Foxglove WebSocket
view) are fed from these, so a channel cannot exist in one and not the other.

The frame tree (FrameTransforms on /tf) follows the project's frame names (docs/architecture.md) and the
UR3 link names of rig/arm/ur3.urdf:

    world -> vehicle -> platform -> arm_base -> shoulder_link -> upper_arm_link -> forearm_link
          -> wrist_1_link -> wrist_2_link -> wrist_3_link -> tool0 -> {ft_sensor, tcp -> contact}
    platform -> camera;  world -> valve -> tag
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from hil.log import schemas
from hil.log.schemas import JsonSchema

ARM_LINKS = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)

_CHAIN = ("world", "vehicle", "platform", "arm_base", *ARM_LINKS, "tool0")
FRAME_PARENT: dict[str, str] = {child: parent for parent, child in zip(_CHAIN, _CHAIN[1:], strict=False)} | {
    "ft_sensor": "tool0",
    "tcp": "tool0",
    "contact": "tcp",
    "camera": "platform",
    "valve": "world",
    "tag": "valve",
}


@dataclass(frozen=True)
class ChannelSpec:
    """A topic, its schema (JSON Schema with a title = the schema name), and what it carries."""

    topic: str
    schema: JsonSchema
    description: str = ""
    metadata: Mapping[str, str] = field(default_factory=dict)

    @property
    def schema_name(self) -> str:
        return str(self.schema["title"])


def scalars(
    topic: str, fields: Sequence[str], description: str, units: Mapping[str, str] | None = None
) -> ChannelSpec:
    return ChannelSpec(topic, schemas.scalars_schema(fields, units), description)


HIL_CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec("/tf", schemas.FRAME_TRANSFORMS, "the frame tree (FRAME_PARENT), one message per arm tick"),
    ChannelSpec("/vehicle/pose", schemas.POSE_IN_FRAME, "vehicle in world, 33 Hz"),
    ChannelSpec("/platform/pose", schemas.POSE_IN_FRAME, "platform top in world, commanded, 33 Hz"),
    ChannelSpec("/tcp/pose", schemas.POSE_IN_FRAME, "measured tcp in world, 125 Hz"),
    ChannelSpec("/tcp/reference", schemas.POSE_IN_FRAME, "reference tcp in world, 125 Hz"),
    ChannelSpec("/tag/pose", schemas.POSE_IN_FRAME, "measured AprilTag in the camera frame, 30 Hz, delayed"),
    ChannelSpec("/ft/wrench", schemas.WRENCH, "raw F/T reading in ft_sensor axes, 125 Hz"),
    ChannelSpec(
        "/contact/wrench", schemas.WRENCH, "compensated wrench f_m in the contact (task) frame, 125 Hz"
    ),
    ChannelSpec(
        "/vehicle/arm_wrench", schemas.WRENCH, "f_b, the arm's wrench on the vehicle (eq. 14), 33 Hz"
    ),
    ChannelSpec("/arm/joints", schemas.JOINT_STATE, "measured joint state, 125 Hz"),
    ChannelSpec("/arm/command", schemas.JOINT_STATE, "commanded q, qd, 125 Hz"),
    scalars("/control/error", ("x", "y", "z", "norm"), "contact position error in world, m, 125 Hz"),
    scalars(
        "/control/integral",
        ("x", "y", "z"),
        "reset PI position integrator (task axes; null on a force-controlled axis), 125 Hz",
    ),
    scalars(
        "/base_motion", ("x", "y", "z", "roll", "pitch", "yaw"), "estimated base motion p_v (KF), 125 Hz"
    ),
    scalars("/disturbance", ("x", "y", "z"), "disturbance position offset in world, m, 33 Hz"),
    scalars("/planner/index", ("o", "o_total", "sigma_min"), "directional manipulability (eq. 8), 125 Hz"),
    ChannelSpec(
        "/engine/timing",
        schemas.COMPONENT_TIMING,
        "per-component step time, wake-up lateness, overruns: one message per component per second of sim "
        "time (and for the last partial second), wall-clock figures",
    ),
    ChannelSpec("/events", schemas.LOG, "contact, optimiser result, safety stops"),
)


def channel_table(channels: Sequence[ChannelSpec] = HIL_CHANNELS) -> dict[str, ChannelSpec]:
    """Channels by topic; a topic may appear once."""
    table: dict[str, ChannelSpec] = {}
    for spec in channels:
        if spec.topic in table:
            raise ValueError(f"channel {spec.topic!r} is defined twice")
        table[spec.topic] = spec
    return table
