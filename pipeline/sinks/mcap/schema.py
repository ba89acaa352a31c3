"""The MCAP channels' JSON schemas: the run's own messages and Foxglove's ``SceneUpdate``."""

from __future__ import annotations

from typing import Any

import tetherlift as tl

STATE_TOPIC = "/tether/state"
RELEASE_TOPIC = "/tether/release"
SCENE_STATIC_TOPIC = "/scene/static"
SCENE_BODIES_TOPIC = "/scene/bodies"
SCENE_RELEASE_ORBIT_TOPIC = "/scene/release_orbit"
SCENE_UPDATE_SCHEMA = "foxglove.SceneUpdate"

#: Fields of a ``/tether/state`` message: those of :class:`tetherlift.Trajectory`.
STATE_FIELDS: tuple[str, ...] = tuple(tl.Trajectory.__dataclass_fields__)

_STATE_DESCRIPTIONS = {
    "t_s": "Simulation time since the start of deployment, s",
    "R_km": "Orbital radius of the centre of mass, km",
    "R_rate_kms": "Radial velocity of the centre of mass, km/s",
    "theta_rad": "True anomaly (orbital angle) of the centre of mass, rad",
    "theta_rate": "Orbital angular rate, units of the mean motion n",
    "alpha_rad": "Pitch (in-plane libration) angle, rad",
    "alpha_rate": "Pitch rate, units of the mean motion n",
    "gamma_rad": "Roll (out-of-plane libration) angle, rad",
    "gamma_rate": "Roll rate, units of the mean motion n",
    "length_km": "Deployed tether length, km",
}

_NUMBER_OR_NULL = {"type": ["number", "null"]}
_VECTOR = {"type": "array", "items": _NUMBER_OR_NULL, "minItems": 3, "maxItems": 3}

STATE_SCHEMA: dict[str, Any] = {
    "title": "tetherlift.TetherState",
    "description": "One sample of a tethered-payload run (null: not finite)",
    "type": "object",
    "properties": {
        name: {**_NUMBER_OR_NULL, "description": _STATE_DESCRIPTIONS.get(name, name)}
        for name in STATE_FIELDS
    },
    "required": list(STATE_FIELDS),
}

RELEASE_SCHEMA: dict[str, Any] = {
    "title": "tetherlift.Release",
    "description": "The payload's release: state and the run's metrics (null: not finite)",
    "type": "object",
    "properties": {
        "release_time_s": {**_NUMBER_OR_NULL, "description": "Release time, s"},
        "position_km": {**_VECTOR, "description": "Payload position at release, km (X-Y-Z)"},
        "velocity_kms": {**_VECTOR, "description": "Payload velocity at release, km/s (X-Y-Z)"},
        **{name: _NUMBER_OR_NULL for name in tl.METRIC_NAMES if name != "release_time_s"},
    },
    "required": ["release_time_s", "position_km", "velocity_kms"],
}


def _object(title: str, **properties: Any) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": properties}


def foxglove_scene_update_schema() -> dict[str, Any]:
    """``foxglove.SceneUpdate`` as published in foxglove/schemas (``schemas/jsonschema``).

    Restricted to the primitives written here (spheres and lines); field names, types and
    titles are those of the published schema.
    """
    number, integer = {"type": "number"}, {"type": "integer"}
    nsec = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    time = _object("time", sec={"type": "integer", "minimum": 0}, nsec=nsec)
    duration = _object("duration", sec=integer, nsec=nsec)
    vector3 = _object("foxglove.Vector3", x=number, y=number, z=number)
    point3 = _object("foxglove.Point3", x=number, y=number, z=number)
    quaternion = _object("foxglove.Quaternion", x=number, y=number, z=number, w=number)
    pose = _object("foxglove.Pose", position=vector3, orientation=quaternion)
    color = _object("foxglove.Color", r=number, g=number, b=number, a=number)
    sphere = _object("foxglove.SpherePrimitive", pose=pose, size=vector3, color=color)
    line_type = {
        "title": "foxglove.LineType",
        "oneOf": [
            {"title": "LINE_STRIP", "const": 0},
            {"title": "LINE_LOOP", "const": 1},
            {"title": "LINE_LIST", "const": 2},
        ],
    }
    line = _object(
        "foxglove.LinePrimitive",
        type=line_type,
        pose=pose,
        thickness=number,
        scale_invariant={"type": "boolean"},
        points={"type": "array", "items": point3},
        color=color,
        colors={"type": "array", "items": color},
        indices={"type": "array", "items": {"type": "integer", "minimum": 0}},
    )
    key_value = _object("foxglove.KeyValuePair", key={"type": "string"}, value={"type": "string"})
    entity = _object(
        "foxglove.SceneEntity",
        timestamp=time,
        frame_id={"type": "string"},
        id={"type": "string"},
        lifetime=duration,
        frame_locked={"type": "boolean"},
        metadata={"type": "array", "items": key_value},
        spheres={"type": "array", "items": sphere},
        lines={"type": "array", "items": line},
    )
    deletion_type = {
        "title": "foxglove.SceneEntityDeletionType",
        "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}],
    }
    deletion = _object(
        "foxglove.SceneEntityDeletion", timestamp=time, type=deletion_type, id={"type": "string"}
    )
    schema = _object(
        SCENE_UPDATE_SCHEMA,
        deletions={"type": "array", "items": deletion},
        entities={"type": "array", "items": entity},
    )
    return {"$comment": "Generated by https://github.com/foxglove/schemas (subset)", **schema}
