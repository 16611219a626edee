"""The channels of an assistio log and their JSON schemas.

Logs are read by people and tools without assistio installed, so the schemas say
what each field means; vectors are JSON arrays, and a non-finite number is null.
"""

from __future__ import annotations

from typing import Any

FRAME_TOPIC = "/frame"
EVENT_TOPIC = "/events"
TIMING_TOPIC = "/timing"

_NUMBER = {"type": ["number", "null"]}
_VECTOR = {"type": ["array", "null"], "items": _NUMBER}
_STAMPED = {"type": ["object", "null"], "properties": {"t": _NUMBER}}
_POSE = {"position": _VECTOR, "orientation": {**_VECTOR, "description": "quaternion x y z w"}}

TRACKED_POSE_SCHEMA: dict[str, Any] = {
    "type": ["object", "null"],
    "description": "a tracked device's pose (m, base frame) with its velocity; not valid "
    "while tracking is lost",
    "properties": {
        "t": _NUMBER,
        **_POSE,
        "valid": {"type": "boolean"},
        "linear_velocity": _VECTOR,
        "angular_velocity": _VECTOR,
    },
}
WRENCH_SCHEMA: dict[str, Any] = {
    "type": ["object", "null"],
    "description": "force (N) and torque (N m) [fx fy fz tx ty tz] acting at a named frame",
    "properties": {"t": _NUMBER, "frame": {"type": "string"}, "values": _VECTOR},
}
SENSORS_SCHEMA: dict[str, Any] = {
    "type": ["object", "null"],
    "description": "sensor arrays by name: proximity distances (m) or contact taxels (0/1)",
    "additionalProperties": {
        "type": "object",
        "properties": {
            "t": _NUMBER,
            "kind": {"enum": ["proximity", "contact"]},
            "names": {"type": "array", "items": {"type": "string"}},
            "values": _VECTOR,
            "ranges": _VECTOR,
        },
    },
}
WORLD_SCHEMA: dict[str, Any] = {
    "type": ["object", "null"],
    "description": "candidate goals and objects to avoid, in the arm base frame",
    "properties": {
        "t": _NUMBER,
        "goals": {"type": "array", "items": {"type": "object", "properties": {
            "name": {"type": "string"}, **_POSE}}},
        "objects": {"type": "array", "items": {"type": "object", "properties": {
            "name": {"type": "string"}, "shape": {"type": "string"}, "size": _VECTOR, **_POSE}}},
    },
}  # fmt: skip

FRAME_SCHEMA: dict[str, Any] = {
    "title": "assistio.Frame",
    "description": "One pipeline tick: inputs, the command after each filter, what was sent.",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "tick start, monotonic seconds"},
        "tick": {"type": "integer"},
        "sample": {
            "type": ["object", "null"],
            "description": "interface sample: raw channels, buttons, optional pose",
            "properties": {
                "t": _NUMBER,
                "seq": {"type": "integer"},
                "channels": _VECTOR,
                "pose": TRACKED_POSE_SCHEMA,
            },
        },
        "state": {
            "type": ["object", "null"],
            "description": "arm state: joint positions (rad) and velocities (rad/s), torques "
            "(N m), the estimated external wrench, sensor arrays, gripper opening",
            "properties": {
                "t": _NUMBER,
                "q": _VECTOR,
                "dq": _VECTOR,
                "tau": _VECTOR,
                "wrench": WRENCH_SCHEMA,
                "sensors": SENSORS_SCHEMA,
                "gripper": _NUMBER,
                "faults": {"type": "array", "items": {"type": "string"}},
            },
        },
        "stages": {
            "type": ["object", "null"],
            "description": (
                "per filter name, the signals it changed (action, twist, joint, ...); a "
                "filter that changed nothing is absent, so each stage's command is the "
                "previous one updated by these"
            ),
            "additionalProperties": {
                "type": "object",
                "properties": {"pose": TRACKED_POSE_SCHEMA, "wrench": WRENCH_SCHEMA,
                               "sensors": SENSORS_SCHEMA, "world": WORLD_SCHEMA},
            },
        },
        "command": {
            "type": "object",
            "description": "the command after the safety stage",
            "properties": {
                "twist": _STAMPED,
                "joint": _STAMPED,
                "impedance": _STAMPED,
                "gripper": _STAMPED,
                "stop": {"type": "boolean"},
                "reasons": {"type": "array", "items": {"type": "string"}},
            },
        },
        "sent": {"type": "object", "description": "what the arm driver actually sent"},
        "annotations": {
            "type": "object",
            "description": "per filter (and sim.NAME per simulator), values it chose to record",
        },
        "timing": {
            "type": "object",
            "properties": {
                "late_us": {"type": "number", "description": "start after the deadline"},
                "latency_us": {"type": "number", "description": "tick start to arm write"},
            },
        },
    },
    "required": ["t", "tick", "command"],
}

EVENT_SCHEMA: dict[str, Any] = {
    "title": "assistio.Event",
    "description": "Something that happened once: a safety stop, a stall, a fault, shutdown.",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "kind": {"type": "string"},
        "message": {"type": "string"},
        "source": {"type": ["string", "null"], "description": "the stage responsible"},
    },
    "required": ["t", "kind", "message"],
}

TIMING_SCHEMA: dict[str, Any] = {
    "title": "assistio.TimingSummary",
    "description": "Cycle statistics of the whole run, written once at the end.",
    "type": "object",
    "properties": {
        name: {"type": "number"}
        for name in (
            "ticks",
            "period_s",
            "mean_period_s",
            "jitter_p50_us",
            "jitter_p99_us",
            "jitter_max_us",
            "work_p50_us",
            "work_p99_us",
            "overruns",
        )
    },
}

CHANNELS: dict[str, tuple[str, dict[str, Any]]] = {
    FRAME_TOPIC: ("assistio.Frame", FRAME_SCHEMA),
    EVENT_TOPIC: ("assistio.Event", EVENT_SCHEMA),
    TIMING_TOPIC: ("assistio.TimingSummary", TIMING_SCHEMA),
}
